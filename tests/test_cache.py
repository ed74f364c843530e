"""Where trained models, studies and batches live (quadtank.cache)."""

import pytest

from quadtank import cache


def test_entries_live_in_the_cache_folder(tmp_path, monkeypatch):
    monkeypatch.setenv(cache.CACHE_ENV, str(tmp_path / "c"))
    assert cache.cache_dir() == tmp_path / "c" and (tmp_path / "c").is_dir()
    assert cache.entry("pinn", "abc", ".pt") == tmp_path / "c" / "pinn" / "abc.pt"
    assert cache.optuna_storage() == f"sqlite:///{tmp_path / 'c' / 'optuna.db'}"
    assert cache.optuna_storage("postgresql://x/y") == "postgresql://x/y"


@pytest.mark.parametrize("kind, key", [("", "k"), ("pinn", ""), ("pinn", "../x"), ("pinn", ".hidden")])
def test_entry_names_are_plain(kind, key):
    with pytest.raises(ValueError):
        cache.entry(kind, key)

"""Run-time settings from the environment (quadtank.settings)."""

import pytest

from quadtank import settings


def test_fast_mode_and_progress(monkeypatch):
    monkeypatch.delenv(settings.FAST_ENV, raising=False)
    monkeypatch.delenv("TQDM_DISABLE", raising=False)
    assert not settings.fast_mode() and not settings.progress_disabled()  # even under pytest
    monkeypatch.setenv("TQDM_DISABLE", "1")
    assert settings.progress_disabled()
    monkeypatch.setenv("TQDM_DISABLE", "0")
    monkeypatch.setenv(settings.FAST_ENV, "yes")
    assert settings.fast_mode() and settings.progress_disabled()


def test_a_bad_flag_is_rejected(monkeypatch):
    monkeypatch.setenv(settings.FAST_ENV, "maybe")
    with pytest.raises(ValueError, match="QUADTANK_FAST"):
        settings.fast_mode()

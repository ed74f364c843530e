"""Run-time settings from the environment (quadtank.core.scales)."""

import pytest

from quadtank.core import scales


def test_fast_mode_and_progress(monkeypatch):
    monkeypatch.delenv(scales.FAST_ENV, raising=False)
    monkeypatch.delenv("TQDM_DISABLE", raising=False)
    assert not scales.fast_mode() and not scales.progress_disabled()  # even under pytest
    monkeypatch.setenv("TQDM_DISABLE", "1")
    assert scales.progress_disabled()
    monkeypatch.setenv("TQDM_DISABLE", "0")
    monkeypatch.setenv(scales.FAST_ENV, "yes")
    assert scales.fast_mode() and scales.progress_disabled()


def test_a_bad_flag_is_rejected(monkeypatch):
    monkeypatch.setenv(scales.FAST_ENV, "maybe")
    with pytest.raises(ValueError, match="QUADTANK_FAST"):
        scales.fast_mode()


def test_pinn_seed_defaults_to_zero_and_sets_every_pinn_s_default(monkeypatch):
    from quadtank.models import pinn

    monkeypatch.delenv(scales.PINN_SEED_ENV, raising=False)
    assert scales.pinn_seed() == 0 and pinn.PINNConfig().seed == 0
    monkeypatch.setenv(scales.PINN_SEED_ENV, "3")
    assert scales.pinn_seed() == 3 and pinn.PINNConfig().seed == 3
    assert pinn.PINNConfig(seed=5).seed == 5  # an explicit seed wins


@pytest.mark.parametrize("value", ["-1", "x", "1.5", "1e3", "10000000000"])
def test_a_bad_pinn_seed_is_rejected_naming_the_variable(monkeypatch, value):
    monkeypatch.setenv(scales.PINN_SEED_ENV, value)
    with pytest.raises(ValueError, match="QUADTANK_PINN_SEED"):
        scales.pinn_seed()


def test_the_two_scales_and_what_they_refuse():
    import dataclasses

    from quadtank.data import dataset

    assert not scales.PAPER.fast and scales.FAST.fast
    assert dataset.ExcitationConfig.at(scales.PAPER) == dataset.ExcitationConfig()
    assert dataset.ExcitationConfig.at(scales.FAST, seed=7) == dataset.ExcitationConfig.fast(seed=7)
    assert scales.PAPER.seconds(675.0) == 675.0 and scales.FAST.seconds(675.0) == 135.0
    assert scales.PAPER.seed_range() == range(10) and scales.FAST.controllers(("pinn", "dpid")) == ("dpid",)
    # the book's own studies run the first seeds of Table V's
    assert scales.PAPER.study_seed_range() == range(5) and scales.FAST.study_seed_range() == range(2)
    for field, value in (("name", "slow"), ("seeds", 0), ("koopman_trials", True), ("time_fraction", 1.5),
                         ("studied", ()), ("study_seeds", 0), ("study_seeds", 11)):
        with pytest.raises(ValueError, match=field):
            dataclasses.replace(scales.FAST, **{field: value})
    with pytest.raises(ValueError, match="paper"):
        scales.PAPER.seconds(-1.0)

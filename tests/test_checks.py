"""The assignment checks (quadtank.course.checks): reference solutions pass, wrong answers fail."""

import numpy as np
import pytest

from quadtank import koopman, nmpc
from quadtank.course import checks
from quadtank.data import dataset
from quadtank.sysid import experiment, identification


@pytest.fixture(scope="module")
def record():
    data = dataset.generate()
    return data, identification.estimate(data, "ekf")


@pytest.fixture(scope="module")
def train(record):
    data, h_est = record
    stop = int(np.argmin(np.abs(data.t - data.split))) + 1
    return h_est[:stop], data.v[: stop - 1]


@pytest.fixture(scope="module")
def baseline(record):
    return checks.dictionary_baseline(*record)


def _passed(found: list) -> bool:
    """Whether every check passed: the answer earned every point."""
    assert found and all(isinstance(c, checks.Check) for c in found)
    return all(c.passed for c in found)


def _said(found: list) -> str:
    return " ".join(c.message for c in found)


def test_assignment_1_reference_solution_passes(record, baseline):
    data, h_est = record
    solution = koopman.Dictionary(koopman.PAPER_FAMILIES[:2])
    found = checks.check_dictionary(solution, data, h_est, 1e-8, baseline=baseline)
    assert _passed(found), _said(found)
    assert sum(c.weight for c in found) == checks.DICTIONARY_POINTS
    # the solution text quotes "above 99.5 %"
    score = checks.holdout_score(data, h_est, solution, 1e-8)
    assert min(s["vaf"] for s in score.values()) >= 99.5 and 99.0 > min(s["vaf"] for s in baseline.values())
    assert f"{min(s['vaf'] for s in score.values()):.2f} %" in _said(found)


@pytest.mark.parametrize("answer", ["default", "linear", "wrong type", "wrong size", "raises"])
def test_assignment_1_wrong_answers_fail_with_a_reason(record, train, baseline, answer):
    data, h_est = record
    dictionary, alpha = {
        "default": (koopman.dictionary(train[0], "paper", 8, 20.0), koopman.PAPER_ALPHA),
        "linear": (koopman.Dictionary([koopman.Elementwise("h", lambda h, lib: h)]), 1e-8),
        "wrong type": ("sqrt(h)", 1e-8),
        "wrong size": (koopman.Dictionary([koopman.Elementwise("h", lambda h, lib: h)], n_x=2), 1e-8),
        "raises": (koopman.Dictionary([koopman.Elementwise("h", lambda h, lib: h),
                                       koopman.Elementwise("bad", lambda h, lib: h["level"])]), 1e-8),
    }[answer]
    found = checks.check_dictionary(dictionary, data, h_est, alpha, baseline=baseline)
    assert not _passed(found)
    assert sum(c.weight for c in found) == checks.DICTIONARY_POINTS and sum(c.weight for c in found if c.passed) < 5
    if answer == "default":
        assert "does not beat the default" in _said(found)
    if answer in ("wrong type", "wrong size", "raises"):  # nothing to fit: one failed check worth every point
        assert [(c.name, c.passed) for c in found] == [("a dictionary", False)]
    if answer == "wrong type":
        assert "Dictionary" in found[0].message
    if answer == "raises":  # the student's error is the grade, not an exception out of the check
        assert found[0].message.startswith("Your dictionary raised IndexError")


@pytest.fixture(scope="module")
def bilinear(record, train):
    """The book's controller model, from the settings the chapter's study finds (fixed here)."""
    data, h_est = record
    cfg = experiment.KoopmanConfig(m=3, sigma=34.486868225645125, alpha=1.208325444192322e-10)
    return koopman.fit_bilinear(train[0], train[1], cfg.dictionary(train[0]), cfg.alpha, data.dt, 4)


@pytest.fixture(scope="module")
def weights_base(bilinear):
    return checks.weights_baseline(bilinear, "sine", seed=0)


def test_assignment_2_reference_solution_passes(bilinear, weights_base):
    found = checks.check_nmpc_weights(nmpc.NMPCConfig(horizon=10, rd=300.0), bilinear, baseline=weights_base)
    assert _passed(found), _said(found)
    assert [c.weight for c in found] == [2, 1, 1] and sum(c.weight for c in found) == checks.NMPC_POINTS
    assert f"against Table IV's {weights_base['rmse']:.4f} cm" in found[0].message


@pytest.mark.parametrize("config, reason", [
    (nmpc.NMPCConfig(), "not better enough"),                       # Table IV itself
    (nmpc.NMPCConfig(horizon=5), "move too much"),               # tight but nervous
    (nmpc.NMPCConfig(q=(5.0, 5.0, 0.0, 0.0)), "not better enough"),  # calm but loose
    (nmpc.NMPCConfig(du_max=1.0), "limits"),                     # changes the plant's limits
])
def test_assignment_2_wrong_answers_fail_with_a_reason(bilinear, weights_base, config, reason):
    found = checks.check_nmpc_weights(config, bilinear, baseline=weights_base)
    assert not _passed(found)
    assert reason in _said(found)


def test_assignment_2_rejects_a_non_config(bilinear, weights_base):
    found = checks.check_nmpc_weights({"horizon": 10}, bilinear, baseline=weights_base)
    assert [(c.name, c.weight, c.passed) for c in found] == [("NMPC settings", checks.NMPC_POINTS, False)]
    assert "NMPCConfig" in found[0].message


@pytest.mark.parametrize("field, kwargs", [
    ("alpha", {"alpha": -1.0}),
    ("alpha", {"alpha": float("nan")}),
    ("target_vaf", {"target_vaf": 120.0}),
    ("target_vaf", {"target_vaf": 0.0}),
    ("baseline", {"baseline": {"h1": {"vaf": "high"}}}),
    ("baseline", {"baseline": {"h1": {"rmse": 0.1}}}),
    ("baseline", {"baseline": [1, 2]}),
])
def test_assignment_1_refuses_bad_instructor_settings_naming_the_field(record, field, kwargs):
    data, h_est = record
    with pytest.raises(ValueError, match=field):
        checks.check_dictionary(koopman.Dictionary(koopman.PAPER_FAMILIES[:2]), data, h_est, **kwargs)


def test_a_diverged_baseline_still_grades(record):
    data, h_est = record
    diverged = {t: {"vaf": float("nan"), "rmse": float("nan")} for t in ("h1", "h2", "h3", "h4")}
    found = checks.check_dictionary(koopman.Dictionary(koopman.PAPER_FAMILIES[:2]), data, h_est, 1e-8,
                                    baseline=diverged)
    assert all(isinstance(c, checks.Check) and c.message for c in found)


def test_the_checks_refuse_a_record_that_is_not_one(record):
    data, h_est = record
    bad = h_est.copy()
    bad[3, 1] = np.nan
    with pytest.raises(ValueError, match="h_est"):
        checks.dictionary_baseline(data, bad)
    with pytest.raises(ValueError, match="h_est"):
        checks.check_dictionary(koopman.Dictionary(koopman.PAPER_FAMILIES[:2]), data, h_est[:-5])
    with pytest.raises(ValueError, match="data"):
        checks.dictionary_baseline({"t": data.t}, h_est)
    with pytest.raises(ValueError, match="dictionary"):
        checks.holdout_score(data, h_est, "sqrt(h)", 1e-8)
    with pytest.raises(ValueError, match="alpha"):
        checks.holdout_score(data, h_est, koopman.Dictionary(koopman.PAPER_FAMILIES[:2]), -1.0)


@pytest.mark.parametrize("field, kwargs", [
    ("improvement", {"improvement": 0.0}),
    ("max_variation", {"max_variation": -1.0}),
    ("seed", {"seed": -3}),
    ("scenario", {"scenario": "ramp"}),
    ("baseline", {"baseline": {"rmse": 0.3}}),
    ("baseline", {"baseline": {"rmse": float("nan"), "variation": 1.0}}),
    ("loop", {"loop": {"dt": 0.2}}),
])
def test_assignment_2_refuses_bad_instructor_settings_before_any_run(bilinear, field, kwargs, monkeypatch):
    monkeypatch.setattr(checks.simulator, "run", lambda *a, **k: pytest.fail("a run started"))
    with pytest.raises(ValueError, match=field):
        checks.check_nmpc_weights(nmpc.NMPCConfig(), bilinear, **kwargs)
    with pytest.raises(ValueError, match="model"):
        checks.weights_baseline("bilinear")

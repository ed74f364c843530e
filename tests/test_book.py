"""Paper-scale regression checks of the book, on what its chapters computed in the last build.

``scripts/book.sh`` executes every chapter at paper scale and each chapter's
:class:`quadtank.report.Findings` writes what it glued to
``$QUADTANK_FINDINGS/<chapter>.json``. These tests read those files and check

- the statements the chapters' prose makes (which model beats which, what
  reproduces the paper, which constraint holds), and
- every figure against the stored reference ``tests/reference/findings.json``
  with a tolerance by kind of figure, timings excepted, and the figures that
  depend on the PINNs' training seed within the spread measured over seeds
  (``tests/findings_compare.py`` states the rules).

``scripts/test.sh`` runs them after the build; on their own they need
``QUADTANK_FINDINGS`` pointing at a paper-scale build's findings.
"""

import json
import math
import os
import re
from pathlib import Path

import findings_compare
import pytest

from quadtank.core import scales

FOLDER = os.environ.get("QUADTANK_FINDINGS")
if not FOLDER:
    pytest.skip("QUADTANK_FINDINGS is not set: build the book (scripts/book.sh) and point it at _build/findings",
                allow_module_level=True)

pytestmark = pytest.mark.paper  # paper-scale regression checks: they read a full build's findings

REFERENCE = Path(__file__).parent / "reference" / "findings.json"
#: What builds with other PINN seeds gave for the figures that depend on the seed (scripts/pinn_spread.sh).
SPREAD = Path(__file__).parent / "reference" / "spread.json"
CHAPTERS = ("theory", "plant", "identification", "generalisation", "collocation", "nmpc", "statistics", "robustness",
            "offsetfree", "nonminimum", "nonminimum_study", "rig")


class _Book(dict):
    """The build's findings by chapter; a test that reads a chapter the build lacks fails, naming it."""

    def __missing__(self, chapter):
        path = Path(FOLDER) / f"{chapter}.json"
        if not path.exists():
            pytest.fail(f"{path} is missing: the {chapter} chapter did not run at paper scale")
        self[chapter] = json.loads(path.read_text())
        return self[chapter]


@pytest.fixture(scope="module")
def book():
    # read on first use: the seed builds of scripts/pinn_spread.sh --only hold some chapters only
    return _Book()


def num(value) -> float:
    """A glued cell as a number ('diverged' is inf)."""
    if isinstance(value, str) and value.strip() == "diverged":
        return math.inf
    return float(value)


def nums(text: str) -> list:
    """Every number in a glued phrase such as '0.203, 0.155, 0.077, 0.058'."""
    return [float(x) for x in re.findall(r"[-+]?\d+\.?\d*(?:e[-+]?\d+)?", text)]


# ----- theory and plant --------------------------------------------------------------------------
def test_theory_examples(book):
    f = book["theory"]
    assert float(f["edmd-err"]) < 1e-10 and f["edmd-w-err"] < 1e-8  # EDMD recovers the exact Koopman subspace
    assert f["toy-bil-err"] < 1e-10 < f["toy-lin-err"]  # bilinear lift exact, linear lift cannot be
    assert num(f["pinn-beyond-1"]) < 0.1 < 1.0 < num(f["pinn-beyond-0"])  # the residual extrapolates


def test_plant_facts(book):
    f = book["plant"]
    assert f["zeros-closed-form-err"] < 1e-9 and f["mp-consistent"] == "yes"
    assert f["v-12-14-err"] < 1e-8
    assert f["sim-error"] < 1e-6 and f["sim-min-level"] >= 0.0
    raw, rw, ekf = ([f[f"err-{k}-{i}"] for i in range(1, 5)] for k in ("raw", "rw", "ekf"))
    assert rw[0] > raw[0]  # the random-walk filter's lag on h1
    assert all(e < 0.5 * r and e < 0.05 for e, r in zip(ekf, rw))


# ----- identification ---------------------------------------------------------------------------
def test_table_iii_reproduces_the_paper(book):
    f = book["identification"]
    assert f["n-obs"] == 32  # Table II
    assert f["pinn-beats"] == "below"  # PINN one-step RMSE at or below the paper's on every tank
    assert num(f["p3-bk-min-vaf"]) >= 99.0 and num(f["p3-pinn-min-vaf"]) >= 99.0
    # reproduction of the Koopman row: smoothed estimates and the study's settings ...
    assert f["rts-tuned-beats"] == "h1, h2, h3, h4" and num(f["p3-rts-tuned-min-vaf"]) >= 99.0
    # ... and not with the paper's causal filter
    assert f["tuned-beats"] != "h1, h2, h3, h4"
    assert f["rts-over-rw-max"] < 0.5
    assert f["oracle-free-max"] < 0.05


def test_hold_out_statements(book):
    f = book["identification"]
    assert num(f["h3-ekf-tuned-min-vaf"]) >= 99.0  # out of sample with the EKF
    assert num(f["h3-rw-tuned-min-vaf"]) < 99.0  # and not with the paper's filter
    assert f["tuned-free-ekf"] < 0.5 * f["baseline-free-ekf-min"]


# ----- identification that generalises ----------------------------------------------------------
def test_default_identification_statements(book):
    f = book["generalisation"]
    assert f["default-matches"] == "yes"  # the study's pick is the package's default
    assert f["default-study-n"] == 40 and f["default-study-unstable"] >= 1 and f["default-table2-worst"] >= 1.0
    for key in ("holdout", "seed7", "paper"):
        assert f[f"def-{key}-action"] == "kept" and f[f"def-{key}-worst"] < 1.0 and f[f"def-{key}-n-obs"] == 8
    assert num(f["def-holdout-min-vaf"]) >= 99.0 and num(f["def-seed7-min-vaf"]) >= 99.0
    assert f["def-paper-beats"] == "h1, h2, h3, h4"
    assert f["def-holdout-linear-rho"] > 1.0  # the linear model on the same families drifts
    assert f["def-paper-pinn-beats"] == "h1, h2, h3, h4" and num(f["def-paper-pinn-min-vaf"]) >= 99.0
    for key in ("holdout", "seed7", "paper"):  # certified as they are: a proven rate, never below the grid's radius
        assert f[f"def-{key}-worst"] <= f[f"def-{key}-cert-rho"] < 1.0, key


def test_checked_and_proven_statements(book):
    f = book["generalisation"]
    # record seed 8: every frozen matrix is stable, yet there is no certificate
    assert f["cert-free-worst"] < 1.0 and f["cert-free-corner-rho"] < 1.0 and f["cert-free-certified"] == "no"
    # enforced: the same observables fitted under the certificate's constraint, proven, and no worse out of sample
    assert f["cert-action"] == "constrained" and f["cert-regressor"] == "stable_ridge" and f["cert-n-obs"] == 8
    assert f["cert-worst"] <= f["cert-rho"] < 1.0
    assert num(f["cert-min-vaf"]) >= num(f["cert-free-min-vaf"]) and num(f["cert-min-vaf"]) >= 99.0


def test_collocation_statements(book):
    f = book["collocation"]
    # out of sample, with the default filter and with the EKF, on two records
    for key in ("ekf-col", "rts-col", "rts-col-7"):
        assert num(f[f"col-{key}-min-vaf"]) >= 99.0, key
    assert num(f["col-ekf-min-vaf"]) < 99.0  # Table II's PINN on the same EKF data
    assert f["col-ekf-col-beyond"] < 0.5 * f["col-ekf-beyond"] and f["col-ekf-col-in"] < f["col-ekf-in"]
    assert f["col-ekf-beyond-share"] > 0.0


# ----- NMPC ---------------------------------------------------------------------------------------
def test_closed_loop_on_seed_0(book):
    f = book["nmpc"]
    assert f["bounds-violation-max"] == 0.0 and f["slew-violation-max"] <= 1e-12
    assert f["failures"] == 0
    assert num(f["steps-bilinear_koopman-ratio"]) <= 1.05 and num(f["steps-pinn-ratio"]) <= 1.10
    for name in ("bilinear_koopman", "pinn"):
        assert num(f[f"sine-{name}-rmse"]) <= 0.0955 and num(f[f"sine-{name}-ratio"]) <= 2.0
    assert num(f["steps-dpid-rmse"]) > 1.3 * max(num(f["steps-bilinear_koopman-rmse"]), num(f["steps-pinn-rmse"]))
    assert f["tau-book-over-best"] <= 1.02  # the book's DPID time constant is the sweep's best, within 2 %


def test_converged_solves_and_estimators(book):
    f = book["nmpc"]
    assert f["conv-rmse-gap"] < 0.005 and num(f["conv-du"]) < 0.05 and f["conv-fail"] == 0
    e = lambda est, scenario, name: num(f[f"est-{est}-{scenario}-{name}"])  # noqa: E731
    assert e("random_walk", "sine", "oracle") > 3 * e("ekf", "sine", "oracle")
    for name in ("bilinear_koopman", "linearization", "oracle"):
        assert e("none", "sine", name) < 1.25 * e("ekf", "sine", name)
    assert e("none", "sine", "dpid") > 3 * e("ekf", "sine", "dpid")


def test_every_real_time_iteration_gives_the_same_inputs(book):
    """The cost table's implementations differ in speed only: inputs equal to sqpmethod's to 1e-9 V."""
    f = book["nmpc"]
    du = {k: num(v) for k, v in f.items() if k.startswith("speed-") and k.endswith("-du")}
    assert len(du) >= 6 and max(du.values()) < 1e-9, du


def test_horizon_statements(book):
    f = book["nmpc"]
    h = lambda n_p, n_c: num(f[f"hor-{n_p}-{n_c}-rmse"])  # noqa: E731
    assert abs(h(25, 3) - h(25, 1)) < 0.01  # move blocking costs nothing
    assert h(50, 1) < h(25, 1) < h(10, 1)  # a longer prediction horizon helps on the steps
    assert num(f["hor-sine-10-rmse"]) < num(f["sine-dpid-rmse"]) < num(f["sine-bilinear_koopman-rmse"])
    assert num(f["hor-sine-10-var"]) > 1.5


# ----- robustness and offset-free control --------------------------------------------------------
def test_robustness_statements(book):
    f = book["robustness"]
    assert num(f["rb-paper-mismatch-min"]) > 0.1  # every NMPC of the paper stays off on every changed plant
    assert num(f["rb-dpid-mismatch-max"]) > 0.05  # and so does the DPID, behind the nominal EKF
    assert num(f["rb-effort-offset"]) < 1e-4
    assert f["rb-n-seeds"] == scales.PAPER.study_seeds and f["rb-n-cases"] == 7
    # the record would spill over a 20 cm rig; the soft limit keeps the NMPC off the rim
    assert num(f["rim-record-max"]) > 20.0 and num(f["rim-record-share"]) > 1.0
    assert f["rim-nolimit-spill"] > 0 and f["rim-limit-spill"] == 0 and num(f["rim-limit-max"]) < 20.0
    assert f["rim-limit-failures"] == 0


def test_offsetfree_statements(book):
    f = book["offsetfree"]
    assert num(f["rb-free-max"]) <= 0.02  # offset-free: bilinear Koopman, PINN and oracle, every plant
    assert num(f["rb-free-all-max"]) <= 0.02  # and every other NMPC
    assert num(f["rb-free-seed-max"]) <= 0.025  # no single run overshoots: the worst seed stays near the mean
    assert num(f["rb-recovery-max"]) <= 60.0 and f["rb-recovery-paper"] == "never"
    assert num(f["rb-steps-ratio-max"]) <= 1.05  # no worse on the nominal step cascade
    assert num(f["rb-steps-offset_free-bilinear_koopman"]) <= 1.05 * 0.3537
    assert f["rb-failures"] == 0 and num(f["rb-violation"]) <= 1e-9
    assert f["rb-n-seeds"] == scales.PAPER.study_seeds and f["rb-n-cases"] == 7
    assert f["rb-n-runs"] == 2 * 6 * scales.PAPER.study_seeds * (7 + 1)  # both formulations, every plant and controller
    assert f["rb-tests-changed-all"] == "yes"  # significantly lower on every changed plant and the disturbance
    assert num(f["rb-tests-nominal-ratio-min"]) < 1.0 < num(f["rb-tests-nominal-ratio-max"])  # "both ways"
    # the same study: the chapter before read the paper formulation's runs of these batches
    assert f["rb-change-time"] == book["robustness"]["rb-change-time"]


def test_nonminimum_statements(book):
    f = book["nonminimum"]
    assert num(f["nmp-zero"]) > 0 and num(f["nmp-rga"]) < 0  # a right-half-plane zero, a negative relative gain
    assert 0 < num(f["nmp-v-min"]) and num(f["nmp-v-max"]) < 6  # every set-point is reachable
    assert num(f["nmp-hz-0-offset"]) > 1.0 and num(f["nmp-hz-1-offset"]) > 1.0  # the paper's NMPC, 5 s and 20 s
    assert num(f["nmp-hz-2-offset"]) > 1.0  # offset-free alone does not turn the loop around
    assert num(f["nmp-hz-3-offset"]) <= 0.05 and num(f["nmp-hz-4-offset"]) <= 0.05  # the steady-state term does
    assert num(f["nmp-short-offset"]) > 0.1  # 200 s steps are too short for this plant
    assert f["nmp-tau-best"] == f["nmp-tau-book"]


def test_nonminimum_study_statements(book):
    f = book["nonminimum_study"]
    assert num(f["nmp-free-max"]) <= 0.05  # bilinear Koopman and oracle, every seed
    assert num(f["nmp-free-all-max"]) <= 0.05  # "every surrogate stays within 0.05 cm"
    assert num(f["nmp-paper-min"]) > 1.0
    assert f["nmp-tests-all"] == "yes"
    assert f["nmp-failures"] == 0 and num(f["nmp-violation"]) <= 1e-9
    assert f["nmp-n-seeds"] == scales.PAPER.study_seeds
    assert f["nmp-tau-book"] == book["nonminimum"]["nmp-tau-best"]  # "the best of the sweep" in the chapter before


def test_statistics_statements(book):
    f = book["statistics"]
    assert f["steps-koopman-dpid-verdict"] == "yes" and f["steps-pinn-dpid-verdict"] == "yes"
    # "on the sinusoid the Koopman NMPC is significantly better with every training of the PINN we tried"; on the
    # steps the verdict depends on the network a training gives (test_the_pinn_training_decides_the_steps_spread)
    assert f["sine-koopman-pinn-verdict"] == "yes" and num(f["sine-koopman-pinn-ratio"]) < 1.0
    assert num(f["steps-koopman-oracle-ratio"]) < 1.05 and num(f["sine-koopman-oracle-ratio"]) < 1.05
    assert num(f["steps-speed-ratio"]) > 2.0 and num(f["sine-speed-ratio"]) > 2.0
    paper = {"steps": {"bilinear_koopman": 0.4403, "pinn": 0.4528}, "sine": {"bilinear_koopman": 0.0955, "pinn": 0.0955}}
    for scenario, rows in paper.items():
        for name, value in rows.items():
            assert num(f[f"{scenario}-{name}-rmse-mean"]) < value
    bands = [num(f[f"steps-{name}-band"]) for name in ("dpid", "pinn", "bilinear_koopman")]
    assert max(bands) < 1.1 * min(bands)
    assert num(f["chatter-pinn"]) > 0 and num(f["chatter-koopman"]) > 0  # glued figures; their comparison: spread
    assert num(f["steps-pinn-oracle-ratio"]) < 1.02  # "the PINN loses less than two" per cent
    assert f["failures"] == 0


def test_the_cluster_gives_the_same_batch(book):
    f = book["statistics"]
    assert f["dask-identical"] == "yes" and f["dask-runs"] >= 8


# ----- on the rig -----------------------------------------------------------------------------------
def test_rig_statements(book):
    """Each controller on the simulated rig tracks as in the simulator, keeps its deadlines, and the watchdog trips."""
    f = book["rig"]
    assert f["rig-speed"] == "20"
    for key in ("dpid", "koopman"):
        # the same scenario and seed: the RMSE within 15 % of the simulated run's, at most 1 % of samples missed
        assert abs(num(f[f"rig-run-{key}-ratio"]) - 1.0) <= 0.15, key
        assert num(f[f"rig-run-{key}-rmse"]) == pytest.approx(num(f[f"rig-run-{key}-ratio"])
                                                              * num(f[f"rig-sim-{key}-rmse"]), rel=2e-3)
        assert f[f"rig-run-{key}-misses"] <= 0.01 * f[f"rig-steps-{key}"] and f[f"rig-run-{key}-bad"] == 0, key
    assert f["rig-steps-dpid"] == f["rig-steps-koopman"] == 1500
    assert f["rig-late-misses"] == f["rig-late-steps"] == 100  # answers three samples late: every sample missed
    watchdog = num(f["rig-watchdog"])
    assert watchdog <= num(f["rig-run-trip-wall"]) <= watchdog + 1.0 and num(f["rig-run-pumps-after"]) == 0.0


# ----- every figure against the stored reference ---------------------------------------------------
@pytest.fixture(scope="module")
def spread():
    assert SPREAD.exists(), f"{SPREAD} is missing: run scripts/pinn_spread.sh"
    return json.loads(SPREAD.read_text())


def test_the_spread_belongs_to_the_reference(spread):
    """The seed spread was measured against this reference: every figure it lists is in it."""
    reference = json.loads(REFERENCE.read_text())
    assert sorted(spread["reference"]) == sorted(reference), "spread.json covers other chapters than the reference"
    for chapter in reference:
        assert spread["reference"][chapter] == findings_compare.digest(reference[chapter]), \
            f"{chapter}: its seed spread was measured against another reference: run scripts/pinn_spread.sh again"
    for chapter, figures in spread["chapters"].items():
        stale = sorted(set(figures) - set(findings_compare.flatten(reference[chapter])))
        assert not stale, f"{chapter}: spread.json lists figures the reference lacks: {stale[:10]}"


def test_the_pinn_training_decides_the_steps_spread(spread):
    """The statistics chapter: trained with another seed, the PINN NMPC could not be told apart from the Koopman
    NMPC on the steps, and moved its inputs around the 600 s step no more than the Koopman NMPC does."""
    stats = spread["chapters"]["statistics"]
    reference = json.loads(REFERENCE.read_text())["statistics"]
    assert "no" in stats["steps-koopman-pinn-verdict"] and reference["steps-koopman-pinn-verdict"] == "yes"
    assert min(num(v) for v in stats["chatter-pinn"]) <= 1.1 * num(reference["chatter-koopman"])
    # and on the sinusoid every training gave the same verdict: the figure is not seed-dependent
    assert "sine-koopman-pinn-verdict" not in stats and reference["sine-koopman-pinn-verdict"] == "yes"


@pytest.mark.parametrize("chapter", CHAPTERS)
def test_figures_match_the_stored_reference(book, spread, chapter):
    assert REFERENCE.exists(), f"{REFERENCE} is missing"
    reference = json.loads(REFERENCE.read_text())[chapter]
    missing, new, wrong = findings_compare.compare(book[chapter], reference, spread["chapters"].get(chapter))
    assert not missing, f"{chapter}: {len(missing)} figures no longer computed: {missing}"
    assert not new, f"{chapter}: {len(new)} figures the reference lacks (store them with scripts/store_findings.py): {new}"
    assert not wrong, f"{chapter}: {len(wrong)} figures moved from the reference, e.g. {wrong[:8]}"

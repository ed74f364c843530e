"""The rules by which tests/test_book.py compares a build's figures with the stored reference."""

import math

import findings_compare as fc
import pytest


def test_kinds():
    assert fc.kind("rho-paper", 1.00026) == "radius"
    assert fc.kind("def-holdout-linear-rho", 1.0003) == "radius"
    assert fc.kind("default-table2-worst", 1.009) == "radius"
    assert fc.kind("worst-ekf", 1.017) == "radius"
    assert fc.kind("worst-u-ekf", "(0.00, 6.00)") == "figure"  # where the worst radius sits, not a radius
    assert fc.kind("p3-bk-min-vaf", "99.37") == "vaf"
    assert fc.kind("table:tab-iii-paper-body[0][VAF, RTS smoother]", "99.81") == "vaf"
    assert fc.kind("table:tab-iii-paper-body[0][RMSE, RTS smoother]", "0.2415") == "figure"
    assert fc.kind("default-study-n", 40) == "exact" and fc.kind("rb-tests-changed-all", "yes") == "exact"
    assert fc.kind("pinn-beats", "below") == "exact" and fc.kind("nmp-height", None) == "exact"
    assert fc.kind("steps-pinn-rtf", "366") == "timing" and fc.kind("table:t[0][RTF]", "2111") == "timing"
    assert fc.kind("dep-rw-free_run-bilinear_koopman", "diverged") == "figure"


def test_a_radius_that_crosses_one_is_a_flip():
    assert not fc.close("rho-paper", 0.995, 1.00026)  # unstable turned stable: 2 % would have passed it
    assert not fc.close("rho-paper", 1.0004, 1.00026)  # 1.4e-4 away
    assert fc.close("rho-paper", 1.00030, 1.00026)
    assert not fc.close("def-holdout-worst", 1.00001, 0.99995)  # within 1e-4, but across 1


def test_vaf_within_a_tenth():
    assert not fc.close("p3-bk-min-vaf", "97.4", "99.37")  # 2 % would have passed it
    assert not fc.close("p3-bk-min-vaf", "99.25", "99.37")
    assert fc.close("p3-bk-min-vaf", "99.30", "99.37")
    assert fc.close("col-ekf-min-vaf", "diverged", "diverged") and not fc.close("col-ekf-min-vaf", "89.9", "diverged")


def test_counts_verdicts_and_figures():
    assert not fc.close("default-study-unstable", 30, 31) and fc.close("default-study-unstable", 31, 31)
    assert not fc.close("rb-tests-changed-all", "no", "yes")
    assert fc.close("kf-random_walk", "0.204, 0.155, 0.077, 0.058", "0.203, 0.155, 0.077, 0.058")
    assert not fc.close("kf-random_walk", "0.303, 0.155, 0.077, 0.058", "0.203, 0.155, 0.077, 0.058")
    assert not fc.close("table:t[0][PINN]", "1.04 (higher)", "1.04 (no difference)")  # the words must stay
    assert fc.close("x", 1.019, 1.0) and not fc.close("x", 1.021, 1.0)
    assert fc.close("x", 1.5e-4, 0.0) and not fc.close("x", 3e-4, 0.0)
    assert not fc.close("x", math.nan, 1.0) and not fc.close("x", "nan", "1.0")
    assert fc.close("steps-pinn-rtf", "1", "366")  # a timing is never compared


def test_tables_are_compared_cell_by_cell():
    ref = {"table:t": {"columns": ["Model", "VAF"], "rows": [["a", "99.50"], ["b", "98.00"]]}}
    same = {"table:t": {"columns": ["Model", "VAF"], "rows": [["a", "99.45"], ["b", "98.00"]]}}
    moved = {"table:t": {"columns": ["Model", "VAF"], "rows": [["a", "99.30"], ["b", "98.00"]]}}
    shorter = {"table:t": {"columns": ["Model", "VAF"], "rows": [["a", "99.50"]]}}
    assert fc.compare(same, ref) == ([], [], [])
    assert fc.compare(moved, ref)[2] == [("table:t[0][VAF]", "99.30", "99.50")]
    missing, new, wrong = fc.compare(shorter, ref)
    assert missing == ["table:t[1][Model]", "table:t[1][VAF]"] and ("table:t:rows", 1, 2) in wrong


def test_a_table_of_metrics_by_row_names_them_and_times_its_speed_rows():
    columns = ["Scenario", "Metric", "Oracle"]
    ref = {"table:v": {"columns": columns, "rows": [["steps", "RMSE [cm]", "0.3533"], ["", "RTF mean", "2323"]]}}
    slower = {"table:v": {"columns": columns, "rows": [["steps", "RMSE [cm]", "0.3533"], ["", "RTF mean", "900"]]}}
    worse = {"table:v": {"columns": columns, "rows": [["steps", "RMSE [cm]", "0.3800"], ["", "RTF mean", "2323"]]}}
    assert "table:v[1: RTF mean][Oracle]" in fc.flatten(ref)
    assert fc.kind("table:v[1: RTF mean][Oracle]", "2323") == "timing"
    assert fc.kind("table:v[0: RMSE [cm]][Oracle]", "0.3533") == "figure"
    assert fc.compare(slower, ref) == ([], [], [])  # another machine's speed
    assert fc.compare(worse, ref)[2] == [("table:v[0: RMSE [cm]][Oracle]", "0.3800", "0.3533")]


def test_a_figure_that_appears_or_disappears_is_reported():
    missing, new, wrong = fc.compare({"a": 1.0, "c": 2.0}, {"a": 1.0, "b": 2.0})
    assert missing == ["b"] and new == ["c"] and wrong == []


def test_seed_dependent_figures_use_their_measured_spread():
    reference = {"hz-pinn": "0.034", "chatter-pinn": "31.7", "iters": 2359, "verdict": "1.04 (no difference)",
                 "hz-oracle": "0.013"}
    builds = [{"hz-pinn": "0.037", "chatter-pinn": "30.0", "iters": 2100, "verdict": "1.03 (no difference)",
               "hz-oracle": "0.013"},
              {"hz-pinn": "0.033", "chatter-pinn": "33.0", "iters": 2400, "verdict": "1.06 (higher)",
               "hz-oracle": "0.013"}]
    spread = fc.seed_dependent(reference, builds)
    assert sorted(spread) == ["chatter-pinn", "hz-pinn", "iters", "verdict"]  # hz-oracle does not move
    assert spread["hz-pinn"] == ["0.037", "0.033"]
    s = fc.Spread(fc.flatten(reference), spread)
    # hz-pinn moved 0.003 at most: allowed SPREAD_FACTOR = 4 times that
    assert fc.SPREAD_FACTOR == 4.0
    assert s.close("hz-pinn", "0.045") and not s.close("hz-pinn", "0.047")
    assert s.close("iters", 3300) and not s.close("iters", 3500)
    assert s.close("verdict", "1.05 (higher)") and not s.close("verdict", "1.05 (lower)")  # words a seed gave
    assert not s.close("hz-pinn", "nan")
    missing, new, wrong = fc.compare({**reference, "hz-pinn": "0.041", "hz-oracle": "0.016"}, reference, spread)
    assert wrong == [("hz-oracle", "0.016", "0.013")]  # not seed-dependent: its own tolerance


def test_a_small_own_spread_is_floored_by_the_chapter_pooled_one():
    reference = {"a": "1.00", "b": "2.00", "c": "10.0"}
    builds = [{"a": "1.10", "b": "2.20", "c": "10.3"}]
    s = fc.Spread(fc.flatten(reference), fc.seed_dependent(reference, builds))
    assert s.pooled == pytest.approx(0.1)  # median of 0.10, 0.10 and 0.03
    assert s.tolerances("c") == [pytest.approx(4 * 0.1 * 10.0)]  # not 4 * 0.3


def test_a_seed_build_without_a_figure_is_refused():
    with pytest.raises(ValueError, match="b: a seed build"):
        fc.seed_dependent({"a": 1.0, "b": 2.0}, [{"a": 1.0}])


def test_digest_follows_the_content():
    assert fc.digest({"a": 1, "b": [1, 2]}) == fc.digest({"b": [1, 2], "a": 1}) != fc.digest({"a": 1, "b": [1, 3]})

"""The chapters' tables and findings (quadtank.report)."""

import json
import math

import numpy as np
import pandas as pd
import pytest

from quadtank import pipeline, report, results


def _scores(rmse, vaf):
    return {t: {"rmse": rmse, "vaf": vaf} for t in ("h1", "h2", "h3", "h4")}


def test_cells_and_phrases():
    assert report.cell(0.123456, 3) == "0.123" and report.cell(float("inf"), 3) == "diverged"
    assert report.cell(float("nan"), 2) == "diverged"
    assert report.tank_list(["h1", "h3"]) == "h1, h3" and report.tank_list([]) == "no tank"


def test_findings_glue_and_write_what_the_chapter_shows(tmp_path, monkeypatch):
    monkeypatch.setenv(report.FINDINGS_ENV, str(tmp_path / "findings"))
    book = report.Findings("demo")
    assert book.add({"a": 1.5, "b": "h1, h2", "c": np.float64(np.inf), "d": np.int64(3)}) == {
        "a": 1.5, "b": "h1, h2", "c": np.inf, "d": 3}
    book.table("tab", pd.DataFrame({"Model": ["x"], "RMSE": ["0.1000"]}))
    saved = json.loads((tmp_path / "findings" / "demo.json").read_text())
    assert saved["a"] == 1.5 and saved["b"] == "h1, h2" and saved["c"] == "inf" and saved["d"] == 3
    assert saved["table:tab"] == {"columns": ["Model", "RMSE"], "rows": [["x", "0.1000"]]}
    assert [p.name for p in (tmp_path / "findings").iterdir()] == ["demo.json"]  # no temp file left
    with pytest.raises(ValueError, match="chapter"):
        report.Findings("a/b")


def test_findings_write_nothing_without_the_variable(tmp_path, monkeypatch):
    monkeypatch.delenv(report.FINDINGS_ENV, raising=False)
    monkeypatch.chdir(tmp_path)
    report.Findings("demo").add({"a": 1})
    assert list(tmp_path.iterdir()) == []


def test_table_iii_lays_out_every_model_and_tank_beside_the_paper():
    res = {"headline": {"bilinear_koopman": _scores(0.2, 99.5), "pinn": _scores(0.19, 99.8),
                        "oracle": _scores(0.01, 100.0)}}
    tuned = {"headline": {"bilinear_tuned": _scores(float("inf"), float("-inf"))}}
    table = report.table_iii({"filter": report.with_tuned(res, tuned)}, paper=True)
    assert list(table.columns) == ["Model", "Tank", "RMSE, filter", "VAF, filter", "paper RMSE", "paper VAF"]
    assert len(table) == 4 * 4
    assert table["Model"].tolist()[::4] == ["Bilinear Koopman (Table II)", "Bilinear Koopman (tuned)", "PINN",
                                            "Oracle (true plant)"]
    assert table.iloc[4]["RMSE, filter"] == "diverged"
    assert table.iloc[0]["paper RMSE"] == f"{pipeline.PAPER_TABLE_III['bilinear_koopman']['rmse'][0]:.4f}"
    assert table.iloc[12]["paper RMSE"] == "–"
    assert report.tanks_at_or_below_paper(res, "pinn", "pinn") == ["h1"]  # 0.19 against 0.2061, 0.1770, ...
    assert report.worst_vaf(res, "pinn") == 99.8


def test_seed_0_table_v_reads_its_cells_from_the_findings():
    n = 50
    t = 0.2 * np.arange(n)
    r = np.full((n, 2), 12.0)
    h = np.zeros((n, 4))
    h[:, :2] = 12.1
    run = results.ClosedLoopResult(t, r, h, h, h, np.ones((n, 2)), np.ones((n, 2)), np.full(n, 1e-3),
                                   np.ones(n, bool), np.array(["ok"] * n), wall_time=0.1)
    perf = {(s, c): results.performance(run) for s in ("steps", "sine") for c in ("oracle", "dpid")}
    viol = {k: results.constraint_violation(run) for k in perf}
    f = report.table_v_seed0_findings(perf, viol)
    assert f["steps-dpid-rmse"] == "0.1000" and f["steps-dpid-ratio"] == "1.000" and f["failures"] == 0
    table = report.table_v_seed0(f, names=("oracle", "dpid"))
    assert table["Controller"].tolist() == ["Oracle", "DPID", "Oracle", "DPID"]
    assert table.iloc[1]["paper RMSE"] == str(pipeline.PAPER_TABLE_V["steps"]["dpid"]["rmse"])
    assert math.isclose(results.input_variation(run), 0.0)

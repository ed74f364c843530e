"""The non-minimum-phase plant in closed loop (quadtank.studies.nonminimum)."""

import numpy as np
import pytest

from quadtank import plant
from quadtank.studies import nonminimum, robustness


def test_the_nonminimum_phase_study_runs_both_formulations_and_resumes(tmp_path):
    from quadtank import models, report

    fitted = {"oracle": models.PlantModel(plant.NONMINIMUM_PHASE, dt=0.2, substeps=4)}
    loop = nonminimum.nonminimum_loop(1200.0)
    np.testing.assert_allclose(loop.h0, plant.steady_state(plant.P_PLUS.v, plant.NONMINIMUM_PHASE))
    half = nonminimum.nonminimum_study(fitted, ("oracle", "dpid"), seeds=range(2), loop=loop, n_jobs=1, progress=False,
                                       formulations=("paper",))
    assert list(half["runs"]) == ["paper"] and (half["ran"], half["reused"]) == (4, 0)
    study = nonminimum.nonminimum_study(fitted, ("oracle", "dpid"), seeds=range(2), loop=loop, n_jobs=1, progress=False)
    assert (study["ran"], study["reused"]) == (4, 4)  # the paper formulation's runs are read back
    assert study["runs"]["paper"] == half["runs"]["paper"]
    free, paper = (study["runs"][f]["nonminimum"] for f in ("offset_free", "paper"))
    # the paper's NMPC runs into an input corner; the offset-free one with the steady-state term settles
    assert min(paper["oracle"]["offset"]) > 1.0 > 0.1 > max(free["oracle"]["offset"])
    assert max(free["dpid"]["offset"]) < 0.2  # the crossed DPID
    assert sum(free["oracle"]["failures"]) == 0
    again = nonminimum.nonminimum_study(fitted, ("oracle", "dpid"), seeds=range(2), loop=loop, n_jobs=1, progress=False)
    assert (again["ran"], again["reused"]) == (0, 8)
    table = report.nonminimum.nonminimum_table(study)
    assert list(table["Formulation"]) == [f.label for f in nonminimum.NONMINIMUM_FORMULATIONS]
    horizons = nonminimum.horizon_study(fitted, "oracle", {"steady": nonminimum.NONMINIMUM_FORMULATIONS[1]}, loop=loop,
                                        progress=False)
    assert horizons["steady"]["offset"] == pytest.approx(np.asarray(free["oracle"]["offset"])[0])
    assert list(report.nonminimum.horizon_table(horizons)["NMPC"]) == ["steady"]
    # the two chapters' findings: the horizons in one, the study over seeds in the other
    f = report.nonminimum.nonminimum_findings(study, robustness.compare_formulations(study))
    assert f["nmp-n-runs"] == 8 and f["nmp-n-seeds"] == 2 and f["nmp-failures"] == 0
    assert float(f["nmp-paper-min"]) > 1.0 > 0.1 > float(f["nmp-free-max"]) == float(f["nmp-free-oracle"])
    assert not any(k.startswith(("nmp-hz", "nmp-short")) for k in f)
    offset = horizons["steady"]["offset"]
    assert report.nonminimum.horizon_findings(horizons, horizons) == {
        "nmp-hz-0-offset": f"{offset:.4f}" if offset < 0.1 else f"{offset:.2f}", "nmp-short-offset": f"{offset:.2f}"}
    with pytest.raises(ValueError, match="short: one variant"):
        report.nonminimum.horizon_findings(horizons, {})
    with pytest.raises(ValueError, match="controller"):
        nonminimum.horizon_study(fitted, "pinn", {"steady": nonminimum.NONMINIMUM_FORMULATIONS[1]}, loop=loop)
    with pytest.raises(ValueError, match="loop"):
        nonminimum.nonminimum_study(fitted, ("oracle",), loop=nonminimum.nonminimum_loop(300.0))
    for wrong in ((), ("paper", "paper"), ("paper-steady",)):
        with pytest.raises(ValueError, match="formulations"):
            nonminimum.nonminimum_study(fitted, ("oracle",), loop=loop, formulations=wrong)

"""The request of a batch's runs in one frozen object (quadtank.studies.runspec)."""

import dataclasses

import pytest

from quadtank import nmpc, plant
from quadtank.controllers import pid
from quadtank.loop import simulator
from quadtank.studies import RunSpec, batch


@pytest.mark.parametrize("field, value", [("scenario", "ramp"), ("loop", {"duration": 20.0}), ("config", None),
                                          ("params", {"k1": 3.0}), ("change", 675.0), ("gains", (1.0, 2.0))])
def test_a_bad_field_is_refused_when_the_request_is_made_and_named(field, value):
    with pytest.raises(ValueError, match=f"^{field} must be"):
        RunSpec(**{"scenario": "steps", field: value})


def test_a_request_is_frozen_and_equal_requests_are_one_key():
    spec = RunSpec("steps", simulator.LoopConfig(duration=20.0))
    with pytest.raises(dataclasses.FrozenInstanceError):
        spec.scenario = "sine"
    same = RunSpec("steps", simulator.LoopConfig(duration=20.0))
    assert spec == same and batch.run_key("dpid", None, 0, spec) == batch.run_key("dpid", None, 0, same)


def test_every_field_of_the_request_is_part_of_a_runs_key():
    base = RunSpec("steps", simulator.LoopConfig(duration=20.0))
    changed = [dataclasses.replace(base, scenario="sine"),
               dataclasses.replace(base, loop=simulator.LoopConfig(duration=30.0)),
               dataclasses.replace(base, config=nmpc.NMPCConfig(horizon=10)),
               dataclasses.replace(base, params=dataclasses.replace(plant.MINIMUM_PHASE, k1=3.0)),
               dataclasses.replace(base, change=simulator.PlantChange(time=10.0, params=plant.NONMINIMUM_PHASE)),
               dataclasses.replace(base, gains=pid.imc_tuning(2.0))]
    keys = {batch.run_key("dpid", None, 0, spec) for spec in [base] + changed}
    assert len(keys) == len(changed) + 1


def test_a_batch_refuses_a_request_that_is_not_a_runspec(tmp_path):
    with pytest.raises(ValueError, match="^spec must be a quadtank.studies.runspec.RunSpec, got str"):
        batch.run_batch("steps", None, ("dpid",), seeds=(0,), directory=tmp_path)
    assert list(tmp_path.iterdir()) == []

"""A setting of the rig in one object (quadtank.data.setting)."""

import dataclasses

import numpy as np
import pytest

from quadtank import plant
from quadtank.controllers import pid
from quadtank.data import setting
from quadtank.loop import simulator
from quadtank.studies import nonminimum, robustness


def test_the_built_in_settings_are_johanssons():
    mp, nmp = setting.MINIMUM_PHASE, setting.NONMINIMUM_PHASE
    assert (mp.params, mp.point, mp.dpid_pairing) == (plant.MINIMUM_PHASE, plant.P_MINUS, "diagonal")
    assert (nmp.params, nmp.point, nmp.dpid_pairing) == (plant.NONMINIMUM_PHASE, plant.P_PLUS, "crossed")
    assert mp.minimum_phase and not nmp.minimum_phase
    assert mp.loop_h0 == plant.P_MINUS.h == simulator.LoopConfig().h0  # the paper's h0
    np.testing.assert_allclose(plant.derivatives(nmp.loop_h0, nmp.point.v, nmp.params), 0.0, atol=1e-9)  # at rest
    assert mp.record.h0 == plant.P_MINUS.h and nmp.record.h0 == plant.P_PLUS.h
    assert setting.named("nonminimum") is nmp and setting.SETTINGS == {"minimum": mp, "nonminimum": nmp}
    with pytest.raises(ValueError, match="plant"):
        setting.named("maximum")


def test_a_changed_plant_keeps_its_settings_pairing_and_point():
    fouled = dataclasses.replace(plant.MINIMUM_PHASE, a1=plant.MINIMUM_PHASE.a1 * 1.1)
    assert setting.of(fouled) is setting.MINIMUM_PHASE
    s = setting.MINIMUM_PHASE.with_params(fouled)
    assert s.params == fouled and s.point == plant.P_MINUS and s.dpid_pairing == "diagonal"
    with pytest.raises(ValueError, match="gamma1"):
        setting.MINIMUM_PHASE.with_params(plant.NONMINIMUM_PHASE)
    with pytest.raises(ValueError, match="params"):
        setting.of("minimum")


def test_each_formulation_has_its_estimator():
    assert setting.MINIMUM_PHASE.estimator("paper") == "ekf"
    assert setting.NONMINIMUM_PHASE.estimator("offset_free") == "ekf_disturbance"
    for form in robustness.FORMULATIONS + nonminimum.NONMINIMUM_FORMULATIONS:
        kind = "offset_free" if form.config.offset_free else "paper"
        assert form.estimator == setting.FORMULATION_ESTIMATORS[kind]
    with pytest.raises(ValueError, match="formulation"):
        setting.MINIMUM_PHASE.estimator("robust")


def test_the_readers_take_the_setting():
    nmp = setting.NONMINIMUM_PHASE
    assert pid.book_gains(plant.NONMINIMUM_PHASE) == pid.imc_tuning(nmp.dpid_tau_c, nmp.point.h, nmp.point.v,
                                                                     nmp.params, "crossed")
    assert simulator.nominal_params(dataclasses.replace(plant.NONMINIMUM_PHASE, k1=3.0)) is plant.NONMINIMUM_PHASE
    loop = nonminimum.nonminimum_loop(600.0)
    assert (loop.h0, loop.u0) == (nmp.loop_h0, nmp.point.v)


def test_a_bad_setting_is_refused_by_field():
    base = setting.MINIMUM_PHASE
    for field, value in (("dpid_pairing", "anti"), ("dpid_tau_c", 0.0), ("loop_h0", (1.0, 2.0)), ("params", None),
                         ("point", (1.0,))):
        with pytest.raises(ValueError, match=field):
            dataclasses.replace(base, **{field: value})

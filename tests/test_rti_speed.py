"""The real-time factor of the book's compiled loops (quadtank.studies.rti_speed)."""

import numpy as np
import pytest

from quadtank.studies import rti_speed


def test_every_real_time_iteration_gives_the_sqpmethod_inputs_in_either_formulation(fitted):
    from quadtank.loop import simulator

    loop = simulator.LoopConfig(duration=4.0)
    inputs = {}
    for offset_free in (False, True):
        speed = rti_speed.rti_speed(fitted, names=("oracle",), loop=loop, offset_free=offset_free)
        base = speed["oracle", "sqpmethod"]["u"]
        assert base.shape == (20, 2) and {label for _, label in speed} >= {"sqpmethod", "fused step", "fused sample"}
        for (_, label), value in speed.items():
            assert np.abs(value["u"] - base).max() < 1e-9, (offset_free, label)
            assert value["rtf"] > 0 and value["step"].shape == (20,)
        inputs[offset_free] = base
    # the two formulations are two controllers: the offset-free one weighs departures from the last input
    assert np.abs(inputs[True] - inputs[False]).max() > 1e-6


def test_rti_speed_refuses_a_formulation_that_is_not_a_bool(fitted):
    with pytest.raises(ValueError, match="offset_free"):
        rti_speed.rti_speed(fitted, names=("oracle",), offset_free="yes")

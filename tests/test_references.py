"""Closed-loop references of Section V-G (quadtank.data.references)."""


import numpy as np
import pytest

from quadtank import plant
from quadtank.data import references


# ----- references ---------------------------------------------------------------
def test_step_cascade_is_section_v_g():
    t = np.arange(5) * 200.0 + 100.0
    np.testing.assert_array_equal(references.step_cascade(t)[:, 0], [12, 15, 10, 14, 16])
    np.testing.assert_array_equal(references.step_cascade(t)[:, 1], [16, 14, 10, 15, 12])
    np.testing.assert_array_equal(references.step_cascade([199.9, 200.0])[:, 0], [12, 15])



def test_sinusoid_is_section_v_g():
    t = np.linspace(0, 1500, 7)
    np.testing.assert_allclose(references.sinusoid(t), np.column_stack([12 + 3 * np.sin(2 * np.pi * t / 400)] * 2))



def test_references_are_checked():
    with pytest.raises(ValueError, match="levels"):
        references.Steps(levels=(12.0, 13.0))
    with pytest.raises(ValueError, match="period"):
        references.Sinusoid(period=0.0)
    with pytest.raises(ValueError, match="scenario"):
        references.scenario("ramp")
    with pytest.raises(ValueError, match="shape"):
        references.evaluate(lambda t: np.zeros((len(t), 3)), np.arange(4.0))
    with pytest.raises(ValueError, match="finite"):
        references.evaluate(lambda t: np.full((len(t), 2), np.nan), np.arange(4.0))


def test_the_long_steps_hold_the_cascade_set_points_600_s_each_and_are_reachable_on_both_plants():
    assert references.scenario("long_steps") is references.long_steps
    assert references.long_steps.levels == references.step_cascade.levels and references.long_steps.hold == 600.0
    np.testing.assert_array_equal(references.long_steps(np.array([599.9, 600.0])), [[12.0, 16.0], [15.0, 14.0]])
    for levels in references.long_steps.levels:
        v = plant.voltages_for_levels(*levels, plant.NONMINIMUM_PHASE)
        assert np.all((v > 1.0) & (v < 5.0))


def test_a_time_far_beyond_the_cascade_keeps_its_last_set_points():
    last = np.asarray(references.step_cascade.levels[-1])
    np.testing.assert_array_equal(references.step_cascade(np.array([1e300, 1e20, 999.9]))[:2], [last, last])


def test_negative_set_points_are_refused():
    with pytest.raises(ValueError, match="levels must be non-negative"):
        references.Steps(levels=((12.0, -1.0),))
    with pytest.raises(ValueError, match="below 0 cm"):
        references.Sinusoid(offset=2.0, amplitude=3.0)
    with pytest.raises(ValueError, match="reference: set-points are water levels"):
        references.evaluate(lambda t: np.full((len(t), 2), -0.5), np.arange(3.0))

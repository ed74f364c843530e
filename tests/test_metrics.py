"""Tests of quadtank.data.metrics against values computed by hand."""

import numpy as np
import pytest

from quadtank.data import metrics

Y = np.array([1.0, 2.0, 4.0, 7.0])
Y_HAT = np.array([2.0, 2.0, 3.0, 9.0])  # errors y - y_hat: -1, 0, 1, -2


def test_hand_computed_values():
    assert metrics.rmse(Y, Y_HAT) == pytest.approx(np.sqrt(6 / 4))  # (1 + 0 + 1 + 4) / 4
    assert metrics.mae(Y, Y_HAT) == pytest.approx(1.0)  # (1 + 0 + 1 + 2) / 4
    assert metrics.nrmse(Y, Y_HAT) == pytest.approx(np.sqrt(1.5) / 6)  # range 7 - 1
    # errors -1, 0, 1, -2: mean -0.5, var (0.25 + 0.25 + 2.25 + 2.25) / 4 = 1.25
    # y: mean 3.5, var (6.25 + 2.25 + 0.25 + 12.25) / 4 = 5.25
    assert metrics.vaf(Y, Y_HAT) == pytest.approx((1 - 1.25 / 5.25) * 100)


def test_table_five_nrmse_arithmetic():
    """Table V: NRMSE = RMSE / (max r - min r), e.g. 0.4403 / 6 = 0.0734 for references 10..16 cm."""
    r = np.array([10.0, 16.0, 12.0])
    h = r + np.array([0.4403, -0.4403, 0.4403])
    assert metrics.rmse(r, h) == pytest.approx(0.4403)
    assert round(float(metrics.nrmse(r, h)), 4) == 0.0734


def test_columns_are_scored_separately():
    y = np.column_stack([Y, 2 * Y])
    y_hat = np.column_stack([Y_HAT, 2 * Y])
    np.testing.assert_allclose(metrics.rmse(y, y_hat), [np.sqrt(1.5), 0.0])
    np.testing.assert_allclose(metrics.vaf(y, y_hat), [(1 - 1.25 / 5.25) * 100, 100.0])


def test_vaf_ignores_offset_but_rmse_does_not():
    assert metrics.vaf(Y, Y + 3.0) == pytest.approx(100.0)
    assert metrics.rmse(Y, Y + 3.0) == pytest.approx(3.0)


@pytest.mark.parametrize("fn", [metrics.rmse, metrics.mae, metrics.nrmse, metrics.vaf])
def test_bad_input(fn):
    with pytest.raises(ValueError, match="y_hat"):
        fn(Y, Y_HAT[:3])
    with pytest.raises(ValueError, match="^y "):
        fn([np.nan, 1.0], [1.0, 1.0])


@pytest.mark.parametrize("fn", [metrics.nrmse, metrics.vaf])
def test_constant_reference_is_rejected(fn):
    with pytest.raises(ValueError, match="constant"):
        fn([2.0, 2.0, 2.0], [1.0, 2.0, 3.0])

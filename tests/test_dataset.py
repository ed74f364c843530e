"""Tests of the identification dataset (Section V-B), the signals and the CLI."""


import numpy as np
import pytest

from quadtank import plant
from quadtank.data import dataset


@pytest.fixture(scope="module")
def data():
    return dataset.generate()


def test_specification_of_section_five_b(data):
    assert data.t.shape == (100001,)
    assert data.dt == pytest.approx(0.05)
    assert data.t[-1] == pytest.approx(5000.0)
    np.testing.assert_array_equal(data.h_true[0], [12.4, 12.7, 1.8, 1.4])
    # steps switch every 50 s (1000 samples) and stay inside [0, 6] V
    changes = np.flatnonzero(np.any(np.diff(data.v_cmd, axis=0) != 0, axis=1)) + 1
    assert set(np.diff(changes)) == {1000}
    assert changes[0] == 1000
    assert data.v_cmd.min() >= 0 and data.v_cmd.max() <= 6
    assert data.v.min() >= 0 and data.v.max() <= 6
    assert data.h.min() >= 0


def test_random_steps_come_from_mt19937_seed_100(data):
    rng = np.random.Generator(np.random.MT19937(100))
    levels = rng.uniform(0, 6, size=(101, 2))
    np.testing.assert_array_equal(data.v_cmd[::1000], levels)


def test_noise_levels(data):
    inside = (data.v > 0) & (data.v < 6)
    assert np.std((data.v - data.v_cmd)[inside]) == pytest.approx(0.1, rel=0.05)
    err = (data.h - data.h_true)[data.h > 0]
    assert np.std(err) == pytest.approx(0.1, rel=0.02)
    assert abs(np.mean(err)) < 2e-3


def test_plant_sees_applied_inputs(data):
    h = plant.simulate(data.h_true[0], data.v[:200], data.dt)
    np.testing.assert_allclose(h, data.h_true[:201], rtol=1e-13)


def test_same_seed_same_numbers_other_seed_other_numbers():
    cfg = dataset.ExcitationConfig(duration=200.0, split=100.0)
    a, b = dataset.generate(cfg), dataset.generate(cfg)
    np.testing.assert_array_equal(a.to_array(), b.to_array())
    c = dataset.generate(dataset.ExcitationConfig(duration=200.0, split=100.0, seed=7))
    assert not np.allclose(a.v_cmd, c.v_cmd)


def test_train_and_validation_windows(data):
    tr, va = data.train, data.validation
    assert tr.t[0] == 0.0 and tr.t[-1] == pytest.approx(2500.0) and tr.t.size == 50001
    assert va.t[0] == pytest.approx(2500.0) and va.t[-1] == pytest.approx(5000.0) and va.t.size == 50001
    np.testing.assert_array_equal(va.h, data.h[50000:])


@pytest.mark.parametrize("field,value", [
    ("duration", -1.0), ("dt", 0.0), ("sigma_u", -0.1), ("sigma_y", np.nan), ("split", 6000.0),
    ("v_high", -1.0), ("h0", (1.0, 2.0)), ("seed", -3), ("duration", 10.01)])
def test_config_rejects_bad_values(field, value):
    with pytest.raises(ValueError, match=field.split("_")[0]):
        dataset.ExcitationConfig(**{field: value})


def test_csv_round_trip_and_columns(tmp_path):
    d = dataset.generate(dataset.ExcitationConfig(duration=20.0, split=10.0))
    path = tmp_path / "d.csv"
    d.to_csv(path)
    header = path.read_text().splitlines()[0].split(",")
    assert header == ["t", "v1_cmd", "v2_cmd", "v1", "v2", "h1_true", "h2_true", "h3_true", "h4_true",
                      "h1", "h2", "h3", "h4"]
    back = dataset.IdentificationData.from_csv(path, split=10.0)
    np.testing.assert_allclose(back.to_array(), d.to_array(), rtol=1e-9)
    assert list(tmp_path.iterdir()) == [path]  # no temporary file left behind


def test_from_csv_rejects_wrong_columns(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("a,b\n1,2\n")
    with pytest.raises(ValueError, match="columns"):
        dataset.IdentificationData.from_csv(path)


def test_transitions_average_the_input_over_each_step():
    h = np.arange(10.0)[:, None] * np.ones((1, 4))
    u = np.arange(9.0)[:, None] * np.ones((1, 2))
    h0, ub, h1 = dataset.transitions(h, u, 4)
    assert h0.shape == (6, 4)
    np.testing.assert_allclose(ub[:, 0], [1.5, 2.5, 3.5, 4.5, 5.5, 6.5])
    np.testing.assert_allclose(h1[:, 0] - h0[:, 0], 4.0)
    with pytest.raises(ValueError, match="stride"):
        dataset.transitions(h, u, 0)

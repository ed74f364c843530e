"""The theory chapter's small systems (quadtank.studies.toys)."""

import numpy as np
import pytest

from quadtank.studies import toys


def test_the_slow_manifold_has_an_exact_koopman_subspace():
    x = np.random.default_rng(0).uniform(-1, 1, (50, 2))
    lift = lambda x: np.column_stack([x[:, 0], x[:, 1], x[:, 0] ** 2])  # noqa: E731
    K = toys.slow_manifold_koopman(0.8, 0.3)
    np.testing.assert_allclose(lift(toys.slow_manifold(x, 0.8, 0.3)), lift(x) @ K.T, atol=1e-14)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(K)), np.sort([0.8, 0.3, 0.64]))
    np.testing.assert_allclose(toys.edmd(lift(x), lift(toys.slow_manifold(x, 0.8, 0.3))), K, atol=1e-10)


def test_the_control_affine_toy_is_seeded_and_bilinear():
    x, u = toys.control_affine_toy(n=30, seed=4)
    y, w = toys.control_affine_toy(n=30, seed=4)
    np.testing.assert_array_equal(x, y)
    np.testing.assert_allclose(x[1:], 0.7 * x[:-1] + 0.4 * u * x[:-1] + 0.1 * u)
    assert toys.STATE_ONLY.size == 1 and toys.STATE_ONLY.n_x == 1


@pytest.mark.parametrize("kwargs, field", [
    (dict(h0=0.0), "h0"), (dict(t_data_end=500.0), "t_data_end"), (dict(v=-1.0), "v"), (dict(noise=float("nan")), "noise"),
    (dict(n_data=1), "n_data"), (dict(n_data=12.5), "n_data"), (dict(params={"k1": 3.0}), "params"),
])
def test_the_one_tank_experiment_checks_its_fields(kwargs, field):
    with pytest.raises(ValueError, match=field):
        toys.OneTank(**kwargs)


def test_the_one_tank_pinn_checks_its_arguments():
    for kwargs, field in ((dict(w_phys=-1.0), "w_phys"), (dict(tank={"h0": 12.4}), "tank"), (dict(epochs=-1), "epochs"),
                          (dict(seed=1.5), "seed")):
        with pytest.raises(ValueError, match=field):
            toys.one_tank_pinn(**{"epochs": 1, **kwargs})


def test_the_residual_lets_the_one_tank_network_extrapolate():
    """Short schedule: the physics-informed network is already far closer beyond the data than the plain one."""
    runs = {w: toys.one_tank_pinn(w_phys=w, epochs=800) for w in (0.0, 1.0)}
    beyond = {w: np.abs(r.h_pred - r.h_true)[r.t > 60.0].max() for w, r in runs.items()}
    assert beyond[1.0] < 0.5 * beyond[0.0]
    assert runs[1.0].residual_rms < runs[0.0].residual_rms


def test_the_one_tank_pinn_trains_on_the_pinns_thread_count_whatever_the_budget(monkeypatch):
    """Its tensors are tiny: a second torch thread only waits, and stalls when another process takes a core."""
    import torch

    from quadtank import plant
    from quadtank.models import pinn

    seen, derivatives = [], plant.derivatives

    def counted(*args, **kwargs):
        seen.append(torch.get_num_threads())
        return derivatives(*args, **kwargs)

    monkeypatch.setattr(plant, "derivatives", counted)
    before = torch.get_num_threads()
    torch.set_num_threads(2)
    try:
        toys.one_tank_pinn(w_phys=1.0, epochs=3)
        assert seen and set(seen) == {pinn.TRAINING_THREADS}
        assert torch.get_num_threads() == 2  # and the caller's count is back afterwards
    finally:
        torch.set_num_threads(before)

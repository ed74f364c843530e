"""The PINN surrogate (Sections II-D, IV-B, V-C)."""

import os
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest
import torch

from quadtank import plant
from quadtank.data import dataset
from quadtank.models import pinn

SHORT = pinn.PINNConfig(hidden_layers=2, width=16, adam_epochs=60, lbfgs_iterations=20, learning_rate=1e-2)


@pytest.fixture(scope="module")
def record():
    return dataset.generate(dataset.ExcitationConfig(duration=300.0, split=150.0, seed=4))


@pytest.fixture(scope="module")
def trained(record):
    return pinn.train(record.h_true, record.v, record.dt, 4, SHORT, progress=False)


def test_physics_residual_vanishes_on_true_trajectories():
    """Eq. of Section IV-B with the plant's RK4 map: R_k = 0 on the plant's own trajectory."""
    rng = np.random.default_rng(0)
    v = rng.uniform(0, 6, size=(200, 2))
    h = plant.simulate(plant.P_MINUS.h, v, 0.2)
    r = pinn.physics_residual(h[:-1], v, h[1:], 0.2, residual="rk4")
    assert np.max(np.abs(r)) < 1e-10


def test_euler_residual_is_second_order_in_dt():
    """The paper's Euler residual is not zero on true trajectories: it shrinks like dt^2."""
    v = np.tile([3.0, 3.0], (1, 1))
    h0 = np.array([[8.0, 9.0, 3.0, 2.0]])
    errs = []
    for dt in (0.2, 0.1, 0.05):
        h1 = plant.simulate(h0[0], v, dt)[1:]
        errs.append(np.max(np.abs(pinn.physics_residual(h0, v, h1, dt, residual="euler"))))
    assert errs[0] > 1e-6
    assert 3.5 < errs[0] / errs[1] < 4.5 and 3.5 < errs[1] / errs[2] < 4.5


def test_physics_target_torch_equals_numpy():
    x = np.array([[10.0, 11.0, 2.0, 1.0], [3.0, 4.0, 0.5, 0.2]])
    u = np.array([[3.0, 2.0], [1.0, 5.0]])
    a = pinn.physics_target(x, u, 0.2)
    b = pinn.physics_target(torch.as_tensor(x), torch.as_tensor(u), 0.2).numpy()
    np.testing.assert_allclose(a, b, rtol=1e-13)


def test_short_training_reduces_the_loss(trained):
    h = trained.history
    assert len(h.adam["total"]) == 60
    assert h.adam["total"][-1] < 0.2 * h.adam["total"][0]
    assert h.lbfgs["total"][-1] <= h.adam["total"][-1] + 1e-9
    assert trained.n_parameters == 6 * 16 + 16 + 16 * 16 + 16 + 16 * 4 + 4


def test_training_is_deterministic(record, trained):
    again = pinn.train(record.h_true, record.v, record.dt, 4, SHORT, progress=False)
    for a, b in zip(trained.weights, again.weights):
        np.testing.assert_array_equal(a, b)


def test_the_weights_do_not_follow_the_thread_budget(record, trained, monkeypatch):
    """A training runs on TRAINING_THREADS whatever the machine offers: the same weights on any core count."""
    assert pinn.TRAINING_THREADS == 1
    monkeypatch.setenv("QUADTANK_THREADS", "2")
    again = pinn.train(record.h_true, record.v, record.dt, 4, SHORT, progress=False)
    for a, b in zip(trained.weights, again.weights):
        np.testing.assert_array_equal(a, b)


def test_bfloat16_training_reaches_the_float32_loss(record, trained):
    """The bfloat16 option only changes the arithmetic of the network passes, not what is learnt."""
    cfg = pinn.PINNConfig(**{**SHORT.__dict__, "precision": "bfloat16"})
    low = pinn.train(record.h_true, record.v, record.dt, 4, cfg, progress=False)
    assert low.weights[0].dtype == np.float64  # exported like any other PINN
    final = lambda m: (m.history.lbfgs["total"] or m.history.adam["total"])[-1]  # noqa: E731
    assert final(low) < 0.2 * low.history.adam["total"][0]
    assert final(low) < 1.5 * final(trained)  # close to float32 on the same short schedule
    x, u = record.h_true[:-4:4], record.v[:-4:4]
    assert np.max(np.abs(low.step(x, u) - trained.step(x, u))) < 0.05  # cm, over one 0.2 s step


def test_pinn_casadi_and_numpy_steps_agree(trained):
    rng = np.random.default_rng(3)
    F = trained.casadi_function()
    for _ in range(10):
        h = rng.uniform(trained.x_low, trained.x_high)
        u = rng.uniform(0, 6, size=2)
        np.testing.assert_allclose(np.array(F(h, u)).ravel(), trained.step(h, u), atol=1e-9)


def test_predictions_are_clipped_to_the_training_range(trained):
    far = trained.x_high + 50.0
    out = trained.step(far, np.array([6.0, 6.0]))
    assert np.all(out <= trained.x_high) and np.all(out >= trained.x_low)
    batch = trained.step(np.tile(trained.x_low, (3, 1)), np.zeros((3, 2)))
    assert batch.shape == (3, 4) and np.all(batch >= trained.x_low)


COLLOCATED = pinn.PINNConfig(hidden_layers=2, width=16, adam_epochs=300, lbfgs_iterations=100, learning_rate=1e-2,
                              scaling="box", collocation=3000)


@pytest.fixture(scope="module")
def collocated(record):
    return pinn.train(record.h_true, record.v, record.dt, 4, COLLOCATED, progress=False)


def test_box_scaling_is_the_operating_box_and_never_clips(record, collocated):
    np.testing.assert_array_equal(collocated.x_low, np.zeros(4))
    np.testing.assert_allclose(collocated.x_high, COLLOCATED.box_margin * record.h_true[::4].max(0))
    np.testing.assert_array_equal(collocated.u_low, np.full(2, pinn.U_BOX[0]))
    np.testing.assert_array_equal(collocated.u_high, np.full(2, pinn.U_BOX[1]))
    assert not collocated.clip
    far = np.array([40.0, 45.0, 35.0, 38.0])  # beyond the box
    np.testing.assert_array_equal(collocated.step(far, np.ones(2)), collocated.raw_step(far, np.ones(2)))
    z, u = ca.MX.sym("z", 4), ca.MX.sym("u", 2)
    f = ca.Function("f", [z, u], [collocated.casadi_step(z, u)])
    np.testing.assert_allclose(np.asarray(f(far, np.ones(2))).ravel(), collocated.step(far, np.ones(2)), atol=1e-9)


def test_collocation_constrains_the_network_where_there_is_no_data(record, collocated):
    """Above the largest level of the record, the collocated network follows the mass balance; the data-only one cannot."""
    data_only = pinn.train(record.h_true, record.v, record.dt, 4,
                           pinn.PINNConfig(**{**COLLOCATED.__dict__, "collocation": 0}), progress=False)
    rng = np.random.default_rng(1)
    top = record.h_true.max(0)
    h = rng.uniform(1.1 * top, COLLOCATED.box_margin * top, (500, 4))  # inside the box, above the data
    u = rng.uniform(0.0, 6.0, (500, 2))
    truth = pinn.physics_target(h, u, 0.2)
    err = {name: np.sqrt(np.mean((net.step(h, u) - truth) ** 2)) for name, net in
           (("collocated", collocated), ("data only", data_only), ("clipped", pinn.train(
               record.h_true, record.v, record.dt, 4, pinn.PINNConfig(**{**SHORT.__dict__}), progress=False)))}
    assert err["collocated"] < 0.25 * err["data only"] and err["collocated"] < 0.25 * err["clipped"], err


def test_a_file_answers_only_the_request_it_was_saved_for(tmp_path, trained):
    path = tmp_path / "net.pt"
    pinn.save(trained, path, key="abc")
    np.testing.assert_array_equal(pinn.load(path, key="abc").weights[0], trained.weights[0])
    with pytest.raises(ValueError, match="trained for another request \\(key abc, not xyz\\)"):
        pinn.load(path, key="xyz")
    pinn.save(trained, path)
    with pytest.raises(ValueError, match="key none, not abc"):
        pinn.load(path, key="abc")
    assert pinn.load(path).n_parameters == trained.n_parameters  # without a key: any quadtank PINN file


def test_save_and_load_roundtrip_with_weights_only(tmp_path, trained):
    path = tmp_path / "net.pt"
    pinn.save(trained, path)
    payload = torch.load(path, weights_only=True)
    assert payload["format"] == "quadtank-pinn-1"
    back = pinn.load(path)
    h = np.array([9.0, 10.0, 2.0, 1.5])
    np.testing.assert_array_equal(back.step(h, np.ones(2)), trained.step(h, np.ones(2)))
    assert back.config == trained.config and back.clip
    assert back.history.adam["total"] == trained.history.adam["total"]


def test_save_and_load_keep_an_unclipped_network(tmp_path, collocated):
    pinn.save(collocated, tmp_path / "box.pt")
    back = pinn.load(tmp_path / "box.pt")
    assert not back.clip and back.config == collocated.config
    far = np.array([40.0, 45.0, 35.0, 38.0])
    np.testing.assert_array_equal(back.step(far, np.ones(2)), collocated.step(far, np.ones(2)))


def test_load_rejects_foreign_files(tmp_path):
    path = tmp_path / "other.pt"
    torch.save({"weights": [torch.zeros(2)]}, path)
    with pytest.raises(ValueError, match="not a quadtank PINN"):
        pinn.load(path)


@pytest.mark.parametrize("kwargs, field", [
    (dict(width=0), "width"), (dict(hidden_layers=1.5), "hidden_layers"), (dict(learning_rate=-1.0), "learning_rate"),
    (dict(w_phys=float("nan")), "w_phys"), (dict(residual="midpoint"), "residual"), (dict(adam_epochs=-1), "adam_epochs"),
    (dict(w_data=0.0, w_phys=0.0), "w_data"), (dict(precision="float16"), "precision"),
    (dict(scaling="minmax"), "scaling"), (dict(collocation=-1, scaling="box"), "collocation"),
    (dict(collocation=10), "collocation"), (dict(collocation=10, scaling="box", w_phys=0.0), "collocation"),
    (dict(box_margin=0.0), "box_margin"), (dict(box_margin=0.9), "box_margin"),
])
def test_config_rejects_bad_values(kwargs, field):
    with pytest.raises(ValueError, match=field):
        pinn.PINNConfig(**kwargs)


def test_train_rejects_bad_records():
    with pytest.raises(ValueError, match="h"):
        pinn.train(np.ones((10, 3)), np.ones((10, 2)), config=SHORT)
    with pytest.raises(ValueError, match="finite"):
        pinn.train(np.full((10, 4), np.nan), np.ones((10, 2)), config=SHORT)


def test_casadi_pinn_expression_is_differentiable(trained):
    z = ca.SX.sym("z", 4)
    u = ca.SX.sym("u", 2)
    J = ca.Function("J", [z, u], [ca.jacobian(trained.casadi_step(z, u), u)])
    h = (trained.x_low + trained.x_high) / 2
    assert np.all(np.isfinite(np.array(J(h, [3.0, 3.0]))))


_TRAIN_IN_A_PROCESS = """
import resource, sys
import numpy as np
from quadtank.core import threads
from quadtank.data import dataset
from quadtank.models import pinn
if sys.argv[1] == "default":
    threads._KEPT.append(False)  # as if the allocator could not be set: glibc's own thresholds
record = dataset.generate(dataset.ExcitationConfig(duration=600.0, split=300.0, seed=4))
config = pinn.PINNConfig(hidden_layers=2, width=48, adam_epochs=30, lbfgs_iterations=10)
# the same training once before: torch's first-use set-up faults its own pages in, and the heap reaches the
# largest size the training needs (L-BFGS's included), which the kept heap then holds
pinn.train(record.h_true, record.v, record.dt, 1, config, progress=False)
counts = []
for _ in range(2):  # the same training twice more, each counted: the smaller count, as a machine's noise only adds
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    net = pinn.train(record.h_true, record.v, record.dt, 1, config, progress=False)
    counts.append(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
np.savez(sys.argv[2], faults=min(counts), *net.weights, *net.biases)
"""


@pytest.mark.skipif(not hasattr(os, "confstr") or "CS_GNU_LIBC_VERSION" not in os.confstr_names,
                    reason="the allocator setting is glibc's")
def test_keeping_freed_memory_changes_where_memory_comes_from_not_the_weights(tmp_path):
    """A training in a process that keeps its freed heap faults far fewer pages in, and gives the same bits."""
    out = {}
    for mode in ("default", "kept"):
        out[mode] = tmp_path / f"{mode}.npz"
        subprocess.run([sys.executable, "-c", _TRAIN_IN_A_PROCESS, mode, str(out[mode])], check=True,
                       env={**os.environ, "OMP_NUM_THREADS": "1"}, timeout=300)
    default, kept = (np.load(out[m]) for m in ("default", "kept"))
    names = [k for k in default.files if k != "faults"]
    assert len(names) == 6  # three layers: weights and biases
    for name in names:
        np.testing.assert_array_equal(default[name], kept[name])
    # each of the 30 + ~10 iterations faulted its activations in again (6000 x 48 float32: 280 pages a tensor);
    # with the heap kept, the second training finds them all in place
    assert int(kept["faults"]) < 0.25 * int(default["faults"]), (int(kept["faults"]), int(default["faults"]))


@pytest.mark.parametrize("damage, said", [
    (lambda p: p["weights"].__setitem__(0, torch.zeros(3, 5)), "layer 0 has shape"),
    (lambda p: p["biases"].pop(), "as many layers"),
    (lambda p: p.__setitem__("extra", 1), "fields no PINN file has"),
    (lambda p: (p["weights"].__setitem__(-1, torch.zeros(3, p["weights"][-1].shape[1])),
                p["biases"].__setitem__(-1, torch.zeros(3))), "not the 4 levels"),
])
def test_a_damaged_pinn_file_is_refused_by_name_never_half_loaded(tmp_path, trained, damage, said):
    path = tmp_path / "net.pt"
    pinn.save(trained, path)
    payload = torch.load(path, weights_only=True)
    damage(payload)
    torch.save(payload, path)
    with pytest.raises(ValueError, match=f"damaged PINN file: .*{said}"):
        pinn.load(path)

import numpy as np
import pytest
import torch

from manidp import spd
from manidp.learning import SPDGMM, EuclideanGMM
from tests.conftest import random_spd


def test_one_component_is_linear_regression():
    gen = np.random.default_rng(0)
    t = gen.uniform(0, 2, 200)
    base = random_spd(1, seed=1)[0].numpy()
    x = base + np.einsum("n,ij->nij", t, np.diag([0.3, -0.2, 0.1])) + 0.01 * gen.standard_normal((200, 3, 3))
    x = 0.5 * (x + np.swapaxes(x, 1, 2))
    model = EuclideanGMM(1, reg=0.0).fit(t, x)
    z = np.concatenate([t[:, None], spd.vech(torch.from_numpy(x)).numpy()], 1)
    mean, cov = z.mean(0), np.cov(z.T, bias=True)
    q = np.array([-1.0, 0.7, 3.0])
    expected = mean[1:] + np.outer(q - mean[0], cov[1:, 0] / cov[0, 0])
    out, _ = model.regress(q)
    assert np.allclose(spd.vech(out).numpy(), expected, atol=1e-10)


def test_flat_regression_can_leave_the_spd_cone_and_says_so():
    """Shrinking an axis linearly: extrapolating the flat model yields a negative axis, SPD-GMR does not."""
    t = np.linspace(0, 1, 50)
    x = np.stack([np.diag([1.05 - t_i, 1.0, 0.5]) for t_i in t])
    q = np.array([0.5, 1.4])
    flat, _ = EuclideanGMM(1).fit(t, x).regress(q)
    assert spd.is_spd(flat).tolist() == [True, False]
    curved, _ = SPDGMM(1).fit(t, x).regress(q)
    assert bool(spd.is_spd(curved).all())


def test_save_load_round_trip(tmp_path):
    t = np.linspace(0, 1, 40)
    x = random_spd(40, seed=2).numpy()
    model = EuclideanGMM(3).fit(t, x)
    loaded = EuclideanGMM.load(model.save(tmp_path / "flat.json"))
    q = np.linspace(0, 1, 7)
    assert torch.equal(loaded.regress(q)[0], model.regress(q)[0])


def test_regress_checks_the_query():
    model = EuclideanGMM(2).fit(np.linspace(0, 1, 20), random_spd(20, seed=3).numpy())
    with pytest.raises(ValueError, match="t_query"):
        model.regress(np.zeros((2, 2)))

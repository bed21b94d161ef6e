import math

import pytest
import torch

from manidp import spd
from manidp.data import SyntheticBMEConfig, synthesize_bme_demos
from manidp.errors import FileFormatError, InvalidInputError, NotFittedError, NotSPDError, ShapeError
from manidp.learning import SPDGMM, EuclideanGMM, load_profile_model
from tests.conftest import random_rotation, random_spd


def _turning_samples(seed: int = 0):
    demos = synthesize_bme_demos(SyntheticBMEConfig(scenario="turning", n_demos=3, n_steps=60, seed=seed))
    return demos.flat()


def _noisy_geodesic(n: int = 80, seed: int = 0):
    """Samples scattered around a geodesic, t in [0, 4] seconds."""
    gen = torch.Generator().manual_seed(seed)
    a, b = random_spd(1, seed=seed + 1)[0], random_spd(1, seed=seed + 2)[0]
    t = torch.rand(n, generator=gen, dtype=torch.float64) * 4
    base = spd.geodesic(a, b, t / 4)
    noise = 0.05 * torch.randn(n, 3, 3, generator=gen, dtype=torch.float64)
    return t, spd.exp_map(
        base, spd.transport(torch.eye(3, dtype=torch.float64).expand(n, 3, 3), base, noise + noise.mT)
    )


def test_one_component_regression_oracle():
    t, x = _noisy_geodesic()
    model = SPDGMM(1).fit(t, x)
    mu_t, mean = model.time_means_[0], model.spd_means_[0]
    at_mean, _ = model.regress(mu_t.reshape(1))
    assert torch.allclose(at_mean[0], mean, atol=1e-12)
    queries = torch.tensor([-1.0, 0.5, 3.0, 6.0], dtype=torch.float64)
    out, _ = model.regress(queries)
    cov = model.covariances_[0]
    slope = spd.unmandel(cov[1:, 0] / cov[0, 0])
    expected = spd.exp_map(mean.expand(4, 3, 3), slope * (queries - mu_t)[:, None, None])
    assert torch.allclose(out, expected, atol=1e-9)


def test_one_component_mean_is_the_karcher_mean():
    t, x = _noisy_geodesic(seed=3)
    model = SPDGMM(1).fit(t, x)
    assert torch.allclose(model.spd_means_[0], spd.mean(x), atol=1e-8)
    assert torch.allclose(model.time_means_[0], t.mean(), atol=1e-12)


def test_rotating_the_data_rotates_the_profile():
    t, x = _turning_samples()
    r = random_rotation(3, seed=4)
    queries = torch.linspace(-0.5, 6.5, 30, dtype=torch.float64)
    out, cov = SPDGMM(4).fit(t, x).regress(queries)
    out_rot, cov_rot = SPDGMM(4).fit(t, r @ torch.from_numpy(x) @ r.T).regress(queries)
    assert torch.allclose(out_rot, r @ out @ r.T, atol=1e-8)
    tr = spd.congruence_matrix(r)
    assert torch.allclose(cov_rot, tr @ cov @ tr.T, atol=1e-8)


def test_regressed_matrices_are_spd_everywhere():
    t, x = _turning_samples(seed=5)
    model = SPDGMM(5).fit(t, x)
    means, covs = model.regress(torch.linspace(-3, 9, 400, dtype=torch.float64))  # data span [0, 5.9] s
    assert bool(spd.is_spd(means).all())
    assert bool((torch.linalg.eigvalsh(covs) > -1e-12).all())
    assert torch.allclose(covs, covs.mT)


def test_far_extrapolation_fails_loudly_not_with_nan():
    t, x = _turning_samples(seed=5)
    model = SPDGMM(5).fit(t, x)
    with pytest.raises(InvalidInputError, match="too far outside the time range"):
        model.regress([1e4])


def test_em_improves_the_likelihood_and_stops():
    t, x = _turning_samples(seed=6)
    model = SPDGMM(5).fit(t, x)
    hist = model.log_likelihood_history_
    assert model.converged_ and model.n_iter_ < model.max_iter
    assert hist[-1] > hist[0]
    assert model.log_likelihood(t, x) == pytest.approx(hist[-1] * len(t), rel=1e-3)


def test_fit_is_deterministic():
    t, x = _turning_samples(seed=7)
    a, b = SPDGMM(5).fit(t, x), SPDGMM(5).fit(t, x)
    assert torch.equal(a.spd_means_, b.spd_means_)


def test_save_load_round_trip(tmp_path):
    t, x = _turning_samples(seed=8)
    model = SPDGMM(5).fit(t, x)
    path = model.save(tmp_path / "profile.json")
    loaded = SPDGMM.load(path)
    q = torch.linspace(0, 6, 13, dtype=torch.float64)
    assert torch.equal(loaded.regress(q)[0], model.regress(q)[0])
    assert isinstance(load_profile_model(path), SPDGMM)


def test_loading_the_wrong_file_is_refused(tmp_path):
    t, x = _turning_samples(seed=9)
    path = EuclideanGMM(3).fit(t, x).save(tmp_path / "flat.json")
    with pytest.raises(FileFormatError, match="not an SPDGMM file"):
        SPDGMM.load(path)
    with pytest.raises(FileFormatError, match="no SPDGMM file"):
        SPDGMM.load(tmp_path / "missing.json")
    (tmp_path / "broken.json").write_text('{"format": "manidp.SPDGMM", "version": 1, "config": {}}')
    with pytest.raises(FileFormatError, match="lacks the SPDGMM field"):
        SPDGMM.load(tmp_path / "broken.json")


def test_bad_inputs_raise_clear_errors():
    t, x = _noisy_geodesic(n=10)
    with pytest.raises(InvalidInputError, match="10 samples for 12 components"):
        SPDGMM(12).fit(t, x)
    with pytest.raises(ShapeError, match="same length"):
        SPDGMM(2).fit(t[:9], x)
    with pytest.raises(ShapeError, match="1-D array"):
        SPDGMM(2).fit(t[:, None], x)
    bad = x.clone()
    bad[4] = torch.diag(torch.tensor([1.0, -1.0, 1.0], dtype=torch.float64))
    with pytest.raises(NotSPDError, match=r"X\[4\] is not positive definite"):
        SPDGMM(2).fit(t, bad)
    asym = x.clone()
    asym[2, 0, 1] += 0.5
    with pytest.raises(NotSPDError, match="not symmetric"):
        SPDGMM(2).fit(t, asym)
    t_nan = t.clone()
    t_nan[0] = math.nan
    with pytest.raises(InvalidInputError, match="NaN"):
        SPDGMM(2).fit(t_nan, x)
    with pytest.raises(InvalidInputError, match="more than one value"):
        SPDGMM(2).fit(torch.zeros(10, dtype=torch.float64), x)
    with pytest.raises(NotFittedError):
        SPDGMM(2).regress([0.0])
    with pytest.raises(ValueError, match="n_components"):
        SPDGMM(0)

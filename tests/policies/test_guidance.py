import numpy as np
import pytest
import torch

from manidp.learning import SPDGMM
from manidp.policies.guidance import GuidanceConfig, ManipulabilityGuidance
from manidp.robot import DualArm
from tests.policies.test_diffusion import _batch, _obs, _policy, dataset  # noqa: F401 (fixture)


@pytest.fixture(scope="module")
def profile(dataset):  # noqa: F811
    """An SPD-GMR profile of the episodes' BAM shifted towards rounder ellipsoids: guidance has work."""
    eps = dataset.episodes
    t = np.concatenate([np.arange(len(e)) * 0.1 for e in eps])
    x = np.concatenate([e.bme for e in eps]) + 0.02 * np.eye(3)
    return SPDGMM(3).fit(t, x)


def _guidance(dataset, profile, arm=None, **kw):  # noqa: F811
    """(policy, its guidance prepared at episode step 5) with GuidanceConfig(**kw) on `arm` (ALOHA)."""
    policy = _policy(dataset)
    g = ManipulabilityGuidance(
        arm or DualArm.aloha(),
        profile,
        policy.normalizers["action"],
        GuidanceConfig(**kw),
        policy.config.horizon,
        policy.config.n_obs_steps,
    )
    g.prepare(episode_step=5)
    return policy, g


def test_guidance_gradient_matches_finite_differences(dataset, profile):  # noqa: F811
    _, g = _guidance(dataset, profile, clip=None)
    a = 0.3 * torch.randn(1, 16, 14, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    grad = -g.gradient(a)
    h = 1e-6
    for k, j in [(0, 0), (3, 2), (9, 8), (15, 11)]:
        e = torch.zeros_like(a)
        e[0, k, j] = h
        fd = (g.cost(a + e) - g.cost(a - e)) / (2 * h)
        assert float(grad[0, k, j]) == pytest.approx(float(fd), rel=1e-5, abs=1e-7)
    assert float(grad[0, :, 6].abs().max()) == 0.0  # grippers do not move the ellipsoid


@pytest.mark.parametrize("variant", ["mean", "eps"])
def test_guidance_lowers_the_objective_and_stays_close(dataset, profile, variant):  # noqa: F811
    policy, g = _guidance(dataset, profile, scale=0.5, variant=variant, clip="value", clip_value=1.0)
    obs = _obs(_batch(dataset, 4))
    plain = policy.sample_normalized(obs, torch.Generator().manual_seed(7))
    guided = policy.sample_normalized(
        obs, torch.Generator().manual_seed(7), step_hook=g.step_hook(policy.sample_scheduler)
    )
    other = policy.sample_normalized(obs, torch.Generator().manual_seed(8))
    assert float(g.cost(guided).mean()) < 0.9 * float(g.cost(plain).mean())
    # closer to the unguided sample of the same seed than another seed's sample is
    assert float((guided - plain).abs().mean()) < 0.6 * float((other - plain).abs().mean())


def test_config_is_checked():
    with pytest.raises(ValueError, match="variant"):
        GuidanceConfig(variant="magic")
    with pytest.raises(ValueError, match="clip"):
        GuidanceConfig(clip="sometimes")


def test_mean_variant_leaves_the_last_step_alone(dataset, profile):  # noqa: F811
    """At the last DDIM step the DDPM posterior variance is 0, so the guided mean is the plain one."""
    policy, g = _guidance(dataset, profile, scale=5.0, variant="mean")
    scheduler = policy.sample_scheduler
    scheduler.set_timesteps(policy.config.num_inference_steps)
    hook = g.step_hook(scheduler)
    x = 0.3 * torch.randn(1, 16, 14, generator=torch.Generator().manual_seed(2))
    last, first = scheduler.timesteps[-1], scheduler.timesteps[0]
    assert torch.equal(hook(x, x, last, torch.zeros_like(x)), x)
    assert not torch.equal(hook(x, x, first, torch.zeros_like(x)), x)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_gradient_clipping_by_value_and_by_norm(dataset, profile, dtype):  # noqa: F811
    a = (0.5 * torch.randn(3, 16, 14, generator=torch.Generator().manual_seed(4))).to(dtype)
    raw = _guidance(dataset, profile, clip=None)[1].gradient(a)
    assert raw.dtype == dtype and raw.shape == a.shape
    by_value = _guidance(dataset, profile, clip="value", clip_value=0.05)[1].gradient(a)
    assert torch.equal(by_value, raw.clamp(-0.05, 0.05))
    limit = 0.5 * float(raw[0].norm())
    by_norm = _guidance(dataset, profile, clip="norm", clip_value=limit)[1].gradient(a)
    norms = by_norm.flatten(1).norm(dim=-1)
    assert bool((norms <= limit * (1 + 1e-5)).all())
    # each sample is rescaled, not bent: parallel to its unclipped gradient, untouched when short
    cosine = torch.nn.functional.cosine_similarity(by_norm.flatten(1), raw.flatten(1), dim=-1)
    assert torch.allclose(cosine, torch.ones_like(cosine), atol=1e-5)
    short = raw.flatten(1).norm(dim=-1) <= limit
    assert torch.allclose(by_norm[short], raw[short], rtol=1e-6)

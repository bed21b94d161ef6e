"""Guidance beyond the paper: Tweedie x0_hat guidance, the step window, the torque-aware objective."""

import json
from dataclasses import replace

import numpy as np
import pytest
import torch

from manidp.errors import FileFormatError, InvalidInputError
from manidp.policies import load_policy
from manidp.policies.guidance import GuidanceConfig
from manidp.policies.manidp import ManiDPPolicy, fit_guidance_profile
from manidp.robot import DualArm
from tests.policies.test_diffusion import _batch, _obs, _policy, dataset  # noqa: F401 (fixture)
from tests.policies.test_guidance import _guidance, profile  # noqa: F401 (fixture)


@pytest.fixture(scope="module")
def torque_profile(dataset):  # noqa: F811
    """SPD-GMR profile of the episodes' torque-weighted BAM (objective "torque_bme")."""
    eps = dataset.episodes
    return fit_guidance_profile(
        [np.arange(len(e)) * 0.1 for e in eps], [e.qpos for e in eps], "aloha", "bam", "torque_bme", 3
    )


def _coefficients(scheduler, t):
    stride = scheduler.config.num_train_timesteps // scheduler.num_inference_steps
    a_t = float(scheduler.alphas_cumprod[t].double())
    a_prev = float(scheduler.alphas_cumprod[t - stride].double()) if t - stride >= 0 else 1.0
    return a_t, a_prev


def test_torque_objective_gradient_matches_finite_differences(dataset, torque_profile):  # noqa: F811
    _, g = _guidance(dataset, torque_profile, clip=None, objective="torque_bme")
    a = 0.3 * torch.randn(1, 16, 14, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    grad = -g.gradient(a)
    assert grad.dtype == torch.float64
    h = 1e-6
    for k, j in [(0, 0), (3, 2), (9, 8), (15, 11), (6, 4)]:
        e = torch.zeros_like(a)
        e[0, k, j] = h
        fd = (g.cost(a + e) - g.cost(a - e)) / (2 * h)
        assert float(grad[0, k, j]) == pytest.approx(float(fd), rel=1e-5, abs=1e-7)
    assert float(grad[0, :, 6].abs().max()) == 0.0


def test_torque_objective_with_equal_limits_is_the_plain_guidance(dataset, profile):  # noqa: F811
    arm = DualArm.aloha()
    unit = replace(arm, limits=replace(arm.limits, torque=torch.full((2, 6), 3.0, dtype=torch.float64)))
    a = 0.3 * torch.randn(2, 16, 14, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    plain = _guidance(dataset, profile, clip=None)[1]
    torque = _guidance(dataset, profile, arm=unit, clip=None, objective="torque_bme")[1]
    assert torch.equal(torque.gradient(a), plain.gradient(a))
    assert torch.equal(torque.cost(a), plain.cost(a))
    # with the robot's own (unequal) limits it is another objective
    real = _guidance(dataset, profile, clip=None, objective="torque_bme")[1]
    assert not torch.allclose(real.gradient(a), plain.gradient(a))


@pytest.mark.parametrize("step", [0, 4, -1])
def test_tweedie_push_is_the_x_t_gradient_through_x0_hat(dataset, profile, step):  # noqa: F811
    """x_prev gains lambda sqrt(abar_prev abar_t) (-grad_{x_t} G_B(x0_hat(x_t))), eps_hat constant (FD)."""
    lam = 0.7
    policy, g = _guidance(dataset, profile, scale=lam, variant="tweedie", clip=None)
    scheduler = policy.sample_scheduler
    scheduler.set_timesteps(policy.config.num_inference_steps)
    t = int(scheduler.timesteps[step])
    a_t, a_prev = _coefficients(scheduler, t)
    gen = torch.Generator().manual_seed(3)
    x0 = 0.3 * torch.randn(1, 16, 14, dtype=torch.float64, generator=gen)  # inside the clip range
    eps = torch.randn(1, 16, 14, dtype=torch.float64, generator=gen)
    x_t = a_t**0.5 * x0 + (1 - a_t) ** 0.5 * eps
    push = g.step_hook(scheduler)(torch.zeros_like(x_t), x_t, torch.tensor(t), eps)

    def objective(x):  # G_B on Tweedie's estimate, eps_hat held constant
        return g.cost((x - (1 - a_t) ** 0.5 * eps) / a_t**0.5)

    h = 1e-6
    for k, j in [(0, 1), (5, 3), (12, 9), (15, 12)]:
        e = torch.zeros_like(x_t)
        e[0, k, j] = h
        fd = float((objective(x_t + e) - objective(x_t - e)) / (2 * h))
        expected = -lam * (a_prev * a_t) ** 0.5 * fd
        assert float(push[0, k, j]) == pytest.approx(expected, rel=1e-5, abs=1e-9)


def test_tweedie_is_the_ddim_step_from_the_guided_clean_estimate(dataset, profile):  # noqa: F811
    """Re-noising x0_hat + lambda g0 with the same eps_hat is the guided step (x0_hat clipped, as DDIM)."""
    lam = 0.5
    policy, g = _guidance(dataset, profile, scale=lam, variant="tweedie")
    scheduler = policy.sample_scheduler
    scheduler.set_timesteps(policy.config.num_inference_steps)
    hook = g.step_hook(scheduler)
    gen = torch.Generator().manual_seed(4)
    x_t = torch.randn(2, 16, 14, generator=gen)
    eps = torch.randn(2, 16, 14, generator=gen)
    for t in scheduler.timesteps[[0, 5, -1]]:
        out = scheduler.step(eps, t, x_t)
        guided = hook(out.prev_sample, x_t, t, eps)
        x0 = out.pred_original_sample  # clipped to [-1, 1]
        _, a_prev = _coefficients(scheduler, int(t))
        expected = a_prev**0.5 * (x0 + lam * g.gradient(x0)) + (1 - a_prev) ** 0.5 * eps
        assert torch.allclose(guided, expected, atol=1e-5)
        assert not torch.equal(guided, out.prev_sample)


@pytest.mark.parametrize(
    "settings",
    [
        {"variant": "mean"},
        {"variant": "eps"},
        {"variant": "tweedie"},
        {"variant": "tweedie", "window": 3},
        {"variant": "mean", "objective": "torque_bme"},
        {"variant": "tweedie", "objective": "torque_bme", "window": 2},
    ],
)
def test_zero_scale_samples_exactly_like_dp(dataset, profile, torque_profile, settings):  # noqa: F811
    model = torque_profile if settings.get("objective") == "torque_bme" else profile
    dp = _policy(dataset)
    manidp = ManiDPPolicy.from_diffusion(dp, model, "aloha", GuidanceConfig(scale=0.0, **settings))
    obs = _obs(_batch(dataset, 3))
    plain = dp.predict_action_chunk(obs, torch.Generator().manual_seed(9))
    zero = manidp.predict_action_chunk(obs, torch.Generator().manual_seed(9), episode_step=6)
    assert torch.equal(zero, plain)
    guided = manidp.with_guidance(scale=0.5).predict_action_chunk(
        obs, torch.Generator().manual_seed(9), episode_step=6
    )
    assert not torch.equal(guided, plain)


@pytest.mark.parametrize("variant", ["mean", "eps", "tweedie"])
def test_a_window_of_all_steps_is_the_unwindowed_variant(dataset, profile, variant):  # noqa: F811
    dp = _policy(dataset)
    n = dp.config.num_inference_steps
    obs = _obs(_batch(dataset, 3))
    chunks = []
    for window in (None, n, n + 4):
        policy = ManiDPPolicy.from_diffusion(
            dp, profile, "aloha", GuidanceConfig(variant=variant, window=window)
        )
        chunks.append(policy.predict_action_chunk(obs, torch.Generator().manual_seed(2), episode_step=3))
    assert torch.equal(chunks[0], chunks[1]) and torch.equal(chunks[0], chunks[2])
    fewer = ManiDPPolicy.from_diffusion(dp, profile, "aloha", GuidanceConfig(variant=variant, window=n - 1))
    assert not torch.equal(
        fewer.predict_action_chunk(obs, torch.Generator().manual_seed(2), episode_step=3), chunks[0]
    )


@pytest.mark.parametrize("variant", ["mean", "tweedie"])
def test_window_guides_only_the_last_k_steps(dataset, profile, variant):  # noqa: F811
    k = 3
    policy, g = _guidance(dataset, profile, scale=1.0, variant=variant, window=k)
    scheduler = policy.sample_scheduler
    scheduler.set_timesteps(policy.config.num_inference_steps)
    hook = g.step_hook(scheduler)
    gen = torch.Generator().manual_seed(5)
    x_t, eps = torch.randn(1, 16, 14, generator=gen), torch.randn(1, 16, 14, generator=gen)
    touched = []
    for t in scheduler.timesteps:
        x_prev = scheduler.step(eps, t, x_t).prev_sample
        touched.append(hook(x_prev, x_t, t, eps) is not x_prev)
    n = len(touched)
    # the paper's mean variant has Sigma = 0 on the very last step, so it leaves that one alone
    expected = [i >= n - k and (variant == "tweedie" or i < n - 1) for i in range(n)]
    assert touched == expected


def test_tweedie_and_torque_guidance_lower_their_objective(dataset, profile, torque_profile):  # noqa: F811
    obs = _obs(_batch(dataset, 4))
    for model, settings in (
        (profile, {"variant": "tweedie", "scale": 0.5}),
        (profile, {"variant": "tweedie", "scale": 0.5, "window": 4}),
        (torque_profile, {"variant": "mean", "scale": 0.5, "objective": "torque_bme"}),
        (torque_profile, {"variant": "tweedie", "scale": 0.5, "objective": "torque_bme"}),
    ):
        policy, g = _guidance(dataset, model, **settings)
        plain = policy.sample_normalized(obs, torch.Generator().manual_seed(7))
        guided = policy.sample_normalized(
            obs, torch.Generator().manual_seed(7), step_hook=g.step_hook(policy.sample_scheduler)
        )
        assert float(g.cost(guided).mean()) < 0.9 * float(g.cost(plain).mean()), settings


@pytest.mark.parametrize(
    ("settings", "match"),
    [
        ({"variant": "paper_plus"}, "variant must be one of"),
        ({"objective": "speed_bme"}, "objective must be one of"),
        ({"window": 0}, "window must be None"),
        ({"window": -2}, "window must be None"),
        ({"window": 2.5}, "window must be None"),
        ({"window": True}, "window must be None"),
        ({"scale": -0.1}, "scale must be a finite number >= 0"),
        ({"scale": float("nan")}, "scale must be a finite number >= 0"),
        ({"clip_value": 0.0}, "clip_value must be a finite number > 0"),
        ({"dt": -0.1}, "dt must be a finite number > 0"),
    ],
)
def test_bad_configs_are_refused_in_one_line(settings, match):
    with pytest.raises(InvalidInputError, match=match) as err:
        GuidanceConfig(**settings)
    assert "\n" not in str(err.value)


def test_from_dict_fills_defaults_and_refuses_unknown_fields():
    assert GuidanceConfig.from_dict({"scale": 0.3, "variant": "eps"}) == GuidanceConfig(
        scale=0.3, variant="eps"
    )
    with pytest.raises(InvalidInputError, match=r"unknown guidance settings \['windw'\]"):
        GuidanceConfig.from_dict({"windw": 3})


def test_saved_variants_round_trip_and_old_configs_load_as_the_paper(dataset, profile, tmp_path):  # noqa: F811
    dp = _policy(dataset)
    policy = ManiDPPolicy.from_diffusion(
        dp, profile, "aloha", GuidanceConfig(scale=0.3, variant="tweedie", window=4)
    )
    folder = policy.save_pretrained(tmp_path / "tweedie")
    loaded = load_policy(folder)
    assert loaded.guidance_config == policy.guidance_config
    obs = _obs(_batch(dataset, 2))
    a = policy.predict_action_chunk(obs, torch.Generator().manual_seed(1), episode_step=2)
    assert torch.equal(a, loaded.predict_action_chunk(obs, torch.Generator().manual_seed(1), episode_step=2))
    assert load_policy(folder, window=None, variant="mean").guidance_config.window is None
    # a config written before window / objective existed: the paper's sampling
    config = folder / "config.json"
    meta = json.loads(config.read_text())
    for key in ("window", "objective"):
        del meta["guidance"][key]
    meta["guidance"]["variant"] = "mean"
    config.write_text(json.dumps(meta))
    old = load_policy(folder)
    assert old.guidance_config == GuidanceConfig(scale=0.3)
    assert old.guidance_config.window is None and old.guidance_config.objective == "bme"
    meta["guidance"]["variant"] = "magic"
    config.write_text(json.dumps(meta))
    with pytest.raises(FileFormatError, match="holds bad guidance settings: variant must be one of") as err:
        load_policy(folder)
    assert "\n" not in str(err.value)


def test_profile_of_the_other_objective_is_refused(dataset, profile, torque_profile):  # noqa: F811
    dp = _policy(dataset)
    with pytest.raises(InvalidInputError, match="fitted for objective 'bme', the guidance uses 'torque_bme'"):
        ManiDPPolicy.from_diffusion(dp, profile, "aloha", GuidanceConfig(objective="torque_bme"))
    with pytest.raises(InvalidInputError, match="fitted for objective 'torque_bme', the guidance uses 'bme'"):
        ManiDPPolicy.from_diffusion(dp, torque_profile, "aloha", GuidanceConfig())
    assert torque_profile.metadata == {
        "robot": "aloha",
        "kind": "bam",
        "objective": "torque_bme",
        "time_unit": "s",
    }
    nova = DualArm.nova2_xtrainer()
    bare = replace(nova, limits=replace(nova.limits, torque=None))
    with pytest.raises(InvalidInputError, match="has none"):
        _guidance(dataset, profile, arm=bare, objective="torque_bme")

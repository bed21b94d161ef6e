import numpy as np
import pytest
import torch

from manidp.errors import FileFormatError
from manidp.policies import load_policy
from manidp.policies.guidance import GuidanceConfig
from manidp.policies.manidp import ManiDPPolicy
from tests.policies.test_diffusion import _batch, _obs, _policy, dataset  # noqa: F401 (fixture)
from tests.policies.test_guidance import profile  # noqa: F401 (fixture)


def _manidp(dataset, profile, **kw):  # noqa: F811
    return ManiDPPolicy.from_diffusion(_policy(dataset), profile, "aloha", GuidanceConfig(scale=0.5, **kw))


def _env_obs(dataset, k):  # noqa: F811
    ep = dataset.episodes[0]
    return {"qpos": ep.qpos[k], "bme": ep.bme[k], "object_state": ep.object_state[k]}


def test_guidance_off_samples_exactly_like_dp(dataset, profile):  # noqa: F811
    dp, manidp = _policy(dataset), _manidp(dataset, profile)
    obs = _obs(_batch(dataset, 2))
    off = manidp.with_guidance(False)
    assert off.name == "dp" and manidp.name == "manidp"
    plain = dp.predict_action_chunk(obs, torch.Generator().manual_seed(3))
    assert torch.equal(off.predict_action_chunk(obs, torch.Generator().manual_seed(3)), plain)
    guided = manidp.predict_action_chunk(obs, torch.Generator().manual_seed(3), episode_step=4)
    assert not torch.equal(guided, plain)


def test_select_action_tracks_the_episode_step_for_the_profile_phase(dataset, profile):  # noqa: F811
    policy = _manidp(dataset, profile)
    seen = []
    prepare = policy.guidance.prepare
    policy.guidance.prepare = lambda step: (seen.append(step), prepare(step))
    policy.reset()
    for k in range(17):
        assert policy.select_action(_env_obs(dataset, k)).shape == (14,)
    assert seen == [0, 8, 16]  # a chunk every n_action_steps, at the newest observation's step
    policy.reset()
    policy.select_action(_env_obs(dataset, 0))
    assert seen[-1] == 0


def test_save_load_round_trip_and_load_policy_switches(dataset, profile, tmp_path):  # noqa: F811
    policy = _manidp(dataset, profile, variant="eps")
    folder = policy.save_pretrained(tmp_path / "manidp")
    assert {p.name for p in folder.iterdir()} == {"config.json", "model.safetensors", "profile.json"}
    loaded = load_policy(folder)
    assert isinstance(loaded, ManiDPPolicy) and loaded.guidance_config == policy.guidance_config
    obs = _obs(_batch(dataset, 2))
    a = policy.predict_action_chunk(obs, torch.Generator().manual_seed(1), episode_step=3)
    b = loaded.predict_action_chunk(obs, torch.Generator().manual_seed(1), episode_step=3)
    assert torch.allclose(a, b, atol=1e-6)
    assert load_policy(folder, guidance="off").name == "dp"
    assert load_policy(folder, scale=2.0).guidance_config.scale == 2.0
    # a DP folder becomes ManiDP with a profile, and stays DP without one
    dp_folder = _policy(dataset).save_pretrained(tmp_path / "dp")
    profile.metadata = {"robot": "aloha", "kind": "bam"}
    profile.save(tmp_path / "profile.json")
    on = load_policy(dp_folder, guidance="on", profile=tmp_path / "profile.json")
    assert isinstance(on, ManiDPPolicy) and on.robot == "aloha"
    assert load_policy(dp_folder).name == "dp"
    with pytest.raises(ValueError, match=r"needs (a )?profile"):
        load_policy(dp_folder, guidance="on")
    with pytest.raises(ValueError, match="need guidance"):
        load_policy(dp_folder, scale=3.0)
    (folder / "profile.json").unlink()
    with pytest.raises(FileFormatError, match=r"profile\.json"):
        load_policy(folder)


def test_profile_for_another_representation_is_refused(dataset, profile):  # noqa: F811
    profile.metadata = {"robot": "aloha", "kind": "brm"}
    try:
        with pytest.raises(ValueError, match="kind 'brm'"):
            _manidp(dataset, profile)
    finally:
        profile.metadata = {}


def test_guided_chunk_has_lower_objective_over_seeds(dataset, profile):  # noqa: F811
    manidp = _manidp(dataset, profile)
    obs = _obs(_batch(dataset, 4))
    costs = []
    for policy in (manidp.with_guidance(False), manidp):
        policy.guidance.prepare(0)
        chunk = policy.predict_action_chunk(obs, torch.Generator().manual_seed(5), episode_step=0)
        costs.append(float(policy.guidance.cost(policy.normalizers["action"].normalize(chunk)).mean()))
    assert costs[1] < costs[0]
    assert np.isfinite(costs).all()

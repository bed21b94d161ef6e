"""Teacher-forced demonstration error (`manidp.eval.demo_error`, `manidp demo-error`): a policy that
returns the recorded actions has error 0, one offset by d has error |d| per joint, the policy is
reset before each episode and sees the episode's own observations in order."""

import json

import numpy as np
import pytest

from manidp.cli import main
from manidp.data.dataset import Episode
from manidp.errors import InvalidInputError
from manidp.eval.demo_error import demonstration_error, summarize


class Replay:
    """Looks up the recorded action of the observation it is shown (its qpos), plus an offset."""

    def __init__(self, episodes, offset=0.0):
        self.table = {e.qpos[t].tobytes(): e.action[t] for e in episodes for t in range(len(e))}
        self.offset, self.resets, self.seen = offset, 0, []

    def reset(self):
        self.resets += 1

    def select_action(self, obs, generator=None):
        self.seen.append(obs["qpos"].copy())
        return self.table[obs["qpos"].tobytes()] + self.offset


def _episode(seed, steps=12, path="ep.hdf5"):
    rng = np.random.default_rng(seed)
    qpos = rng.normal(size=(steps, 14))
    return Episode(
        path=path,
        qpos=qpos,
        action=qpos + 0.1,
        object_state=rng.normal(size=(steps, 7)),
        bme=np.repeat(np.eye(3)[None], steps, 0),
    )


def test_recorded_actions_have_zero_error_and_an_offset_shows_per_joint():
    episode = _episode(0)
    exact = demonstration_error(Replay([episode]), episode)
    assert exact.errors.shape == (12, 14) and exact.arm_mean == 0.0
    offset = np.linspace(0.0, 0.13, 14)
    shifted = demonstration_error(Replay([episode], offset), episode)
    np.testing.assert_allclose(shifted.mean_abs, offset, atol=1e-12)
    arm = np.r_[0:6, 7:13]
    assert shifted.arm_mean == pytest.approx(offset[arm].mean())


def test_the_policy_is_reset_and_sees_the_episode_in_order():
    episodes = [_episode(1, path="a.hdf5"), _episode(2, steps=5, path="b.hdf5")]
    policy = Replay(episodes)
    results = [demonstration_error(policy, e) for e in episodes]
    assert policy.resets == 2
    np.testing.assert_array_equal(np.array(policy.seen), np.concatenate([e.qpos for e in episodes]))
    summary = summarize(results, [f"j{i}" for i in range(14)])
    assert summary["episodes"] == 2 and [r["steps"] for r in summary["per_episode"]] == [12, 5]
    with pytest.raises(InvalidInputError, match="3 joint names for 14 joints"):
        summarize(results, ["a", "b", "c"])


def test_a_policy_of_another_action_width_is_refused():
    episode = _episode(3)

    class Narrow(Replay):
        def select_action(self, obs, generator=None):
            return super().select_action(obs)[:12]

    with pytest.raises(InvalidInputError, match=r"\(12,\) per step, the episode's \(14,\)"):
        demonstration_error(Narrow([episode]), episode)


def test_the_command_names_the_joints_and_writes_its_summary(tmp_path, capsys, monkeypatch):
    import types

    import manidp.policies
    from manidp.data.formats import load_training_episodes

    data = tmp_path / "data"
    data.mkdir()
    for seed in range(2):
        out = str(data / f"e{seed}.hdf5")
        assert main(["synth-episode", "--steps", "10", "--seed", str(seed), "--out", out]) == 0
    episodes = load_training_episodes(data, robot="aloha")
    policy = Replay(episodes, offset=0.05)
    policy.name, policy.config = "replay", types.SimpleNamespace(cameras=())
    monkeypatch.setattr(manidp.policies, "load_policy", lambda *a, **k: policy)
    out = tmp_path / "err.json"
    argv = ["demo-error", "--policy", str(tmp_path), "--data", str(data), "--out", str(out)]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "left_forearm_roll" in printed and "right_gripper" in printed
    summary = json.loads(out.read_text())
    assert summary["episodes"] == 2 and summary["arm_mean_abs_rad"] == pytest.approx(0.05)
    assert list(summary["per_joint"])[6] == "left_gripper"

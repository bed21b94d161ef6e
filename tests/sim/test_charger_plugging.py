"""Charger plugging v1: both objects start free on the table at random poses, each hand grasps its
object by a real closing grasp, the fit engages only on an aligned entry. Tuning seeds 60000+."""

import numpy as np
import pytest

from manidp import sim
from manidp.sim.tasks.charger_plugging import ENGAGE_LATERAL

TASK = "charger_plugging"
SEED = 60000


@pytest.fixture(scope="module")
def env():
    e = sim.make(TASK)
    yield e
    e.close()


def _run(env, policy, seed, steps=None, watch=None):
    obs, info = env.reset(seed=seed)
    for _ in range(steps or env.task.info.episode_steps):
        obs, _, _, _, info = env.step(policy(obs))
        if watch is not None:
            watch(env, obs)
    return obs, info


def test_start_state_is_free_and_placed_over_the_ranges(env):
    """Nothing is held or welded at reset; the socket varies by +-5 cm, the charger over 10 x 20 cm
    with yaw; the first observation does not depend on the hidden friction."""
    m = env.model
    pos = {"socket": [], "charger": []}
    yaws = []
    for k in range(40):
        obs, info = env.reset(seed=SEED + k)
        assert obs["object_state"].shape == (20,) and not info["success"]
        assert not env.data.eq_active.any()
        for name in pos:
            body = m.body(name).id
            assert m.body_rootid[body] == body  # a free body, no robot ancestor
            pos[name].append(env.data.xpos[body, :2].copy())
        x = env.data.xmat[m.body("charger").id].reshape(3, 3)[:, 0]
        yaws.append(np.arctan2(-x[1], -x[0]))
    ranges = {k: np.ptp(np.array(v), axis=0) for k, v in pos.items()}
    assert (ranges["socket"] >= 0.08).all()  # +-5 cm drawn; 40 draws span most of it
    assert ranges["charger"][0] >= 0.08 and ranges["charger"][1] >= 0.16
    assert np.ptp(yaws) > np.deg2rad(45)
    lo, hi = env.task.info.difficulty
    a, _ = env.reset(seed=SEED, options={"difficulty": lo})
    b, _ = env.reset(seed=SEED, options={"difficulty": hi})
    np.testing.assert_array_equal(a["object_state"], b["object_state"])
    np.testing.assert_array_equal(a["qpos"], b["qpos"])


def test_grasps_engage_only_when_the_gripper_closes(env):
    """The compatible expert with both grippers held open touches the objects but never grasps
    them; with its own gripper commands it grasps both."""
    for opening, grasps in ((1.0, False), (None, True)):
        expert = sim.make_expert(TASK, posture=0.0, seed=SEED, style="steady")
        seen = []

        def policy(obs, expert=expert, opening=opening):
            action = expert(obs)
            if opening is not None:
                action[[6, 13]] = opening
            return action

        _run(
            env,
            policy,
            SEED,
            steps=60,
            watch=lambda e, o, seen=seen: seen.append(o["object_state"][16:20].copy()),
        )
        seen = np.array(seen)
        assert seen[:, 2:].max(axis=0).min() == 1.0  # both pads touched their objects
        assert bool(seen[:, :2].max(axis=0).min()) == grasps


def test_compatible_expert_picks_both_and_enters_the_mouth(env):
    expert = sim.make_expert(TASK, posture=0.0, seed=SEED, style="steady")
    lateral = []

    def watch(e, obs):
        lateral.append(np.abs(e.task._tip_in_mouth(e.data)[0][1:]).max())

    obs, _ = _run(env, expert, SEED, steps=95, watch=watch)
    assert obs["object_state"][15] == 1.0  # the fit engaged: aligned in the bore
    assert min(lateral) <= ENGAGE_LATERAL


def test_idle_never_succeeds(env):
    from manidp.sim.validate import HoldStart

    obs, info = _run(env, HoldStart(), SEED + 1)
    assert not info["success"] and obs["object_state"][15] == 0.0


def _expert_success(posture, difficulty, seed=SEED, **env_kwargs):
    """Whether the steady expert at `posture` inserts the charger at friction `difficulty`."""
    from manidp.sim.env import BimanualEnv

    e = BimanualEnv(TASK, **env_kwargs)
    try:
        expert = sim.make_expert(TASK, posture=posture, seed=seed, style="steady")
        obs, info = e.reset(seed=seed, options={"difficulty": difficulty})
        for _ in range(e.task.info.episode_steps):
            obs, _, _, _, info = e.step(expert(obs))
            if info["success"]:
                break
        return info["success"]
    finally:
        e.close()


def test_posture_decides_through_the_torque_limits():
    """At the hardest friction the level (compatible) grasp inserts, the steep one does not; at
    260 N the steep one fails too, and inserts once the arms' torque limits are raised tenfold;
    at the easiest friction it inserts (a margin, not a gate)."""
    lo, hi = sim.make(TASK).task.info.difficulty
    assert _expert_success(0.0, hi)
    assert not _expert_success(1.0, hi)
    assert not _expert_success(1.0, 260.0)
    assert _expert_success(1.0, 260.0, torque_scale=10.0)
    assert _expert_success(1.0, lo)


def test_posture_map_is_continuous():
    from manidp.sim.tasks.charger_plugging import posture_pitch

    s = np.linspace(0, 1, 201)
    p = np.array([posture_pitch(v) for v in s])
    assert np.all(np.diff(p) > 0) and np.abs(np.diff(p)).max() < 0.02

"""The v1 tasks' validity properties that fit the default suite, on every task: placement at the
scale of standard benchmarks, nothing held by a hand at reset, the hidden demand invisible in the
first observation, and a recorded demonstration that fails when replayed open loop elsewhere."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from manidp import sim
from manidp.sim.env import START_JITTER, BimanualEnv
from manidp.sim.rollout import replay_actions, run_episode

TASKS = sorted(sim.TASKS)
RESETS = 100
LOOSE_RANGE = (0.10, 0.20)  # m: loose objects over at least 10 x 20 cm (DESIGN)
FIXTURE_RANGE = 0.10  # m: fixtures over at least +-5 cm in x and y
COVERED = 0.95  # share of a declared range that 100 uniform draws cover (expected about 98 %)
TEST_SEED = 25_000  # seeds of these tests, apart from the validation's


@pytest.fixture(scope="module", params=TASKS)
def env(request):
    e = BimanualEnv(request.param)
    yield e
    e.close()


def _yaw(xmat: np.ndarray) -> float:
    return float(np.arctan2(xmat[3], xmat[0]))  # rotation about world z of the body's x axis


def test_every_task_declares_what_it_places(env):
    info = env.task.info
    assert info.loose_objects or info.fixtures, f"{info.name} randomises no object"
    for name in (*info.loose_objects, *info.fixtures):
        env.model.body(name)  # raises KeyError when the body does not exist


def test_placement_at_benchmark_scale(env):
    info, model, data = env.task.info, env.model, env.data
    names = (*info.loose_objects, *info.fixtures)
    poses = {n: [] for n in names}
    for i in range(RESETS):
        env.reset(seed=TEST_SEED + i)
        for n in names:
            body = model.body(n).id
            poses[n].append((*data.xpos[body][:2], _yaw(data.xmat[body])))
    for n in info.loose_objects:
        p = np.array(poses[n])
        extent = sorted(np.ptp(p[:, :2], axis=0))
        assert extent[0] >= COVERED * LOOSE_RANGE[0] and extent[1] >= COVERED * LOOSE_RANGE[1], (n, extent)
        if info.yaw_range > 0:
            assert np.ptp(p[:, 2]) >= COVERED * 2 * info.yaw_range, (n, np.ptp(p[:, 2]))
    for n in info.fixtures:
        extent = np.ptp(np.array(poses[n])[:, :2], axis=0)
        assert (extent >= COVERED * FIXTURE_RANGE).all(), (n, extent)


def test_nothing_is_held_or_welded_at_reset(env):
    model, data = env.model, env.data
    robot = {b for b in range(model.nbody) if model.body(b).name.startswith("vx300s")}
    for b in range(1, model.nbody):
        if b in robot:
            continue
        parent = model.body_parentid[b]
        while parent != 0:
            assert parent not in robot, f"{model.body(b).name} hangs from {model.body(parent).name}"
            parent = model.body_parentid[parent]
    for i in range(3):
        env.reset(seed=TEST_SEED + i)
        assert not data.eq_active.any(), [model.equality(e).name for e in np.flatnonzero(data.eq_active)]
        robot_geoms = {g for g in range(model.ngeom) if model.geom_bodyid[g] in robot}
        for c in data.contact[: data.ncon]:
            ours = (c.geom1 in robot_geoms) + (c.geom2 in robot_geoms)
            other = c.geom2 if c.geom1 in robot_geoms else c.geom1
            assert (
                ours != 1
                or model.geom_bodyid[other] == 0
                or model.body(model.geom_bodyid[other]).name.startswith("table")
            ), f"{model.geom(other).name} touches the robot at reset"


def test_the_hidden_demand_never_shows_in_the_first_observation(env):
    low, high = env.task.info.difficulty
    for i in range(3):
        easy, info_easy = env.reset(seed=TEST_SEED + i, options={"difficulty": low})
        hard, info_hard = env.reset(seed=TEST_SEED + i, options={"difficulty": high})
        assert info_easy["difficulty"] == low and info_hard["difficulty"] == high
        for key in ("qpos", "qvel", "object_state", "bme"):
            np.testing.assert_array_equal(easy[key], hard[key], err_msg=f"{key} shows the difficulty")


def test_start_joints_are_jittered(env):
    starts = np.array([env.reset(seed=TEST_SEED + i)[0]["qpos"][np.r_[0:6, 7:13]] for i in range(20)])
    assert 0.5 * START_JITTER < starts.std(axis=0).mean() < 2.0 * START_JITTER


def test_a_recorded_demonstration_fails_open_loop_on_other_seeds(env):
    """The task needs feedback: the compatible expert's actions, which succeed on their own seed
    (determinism), fail on most other seeds (validity allows at most 20 %)."""
    task = env.task.info.name
    rec = run_episode(env, sim.make_expert(task, "compatible", seed=TEST_SEED), TEST_SEED, until_done=True)
    assert rec.success
    assert replay_actions(env, rec.action, TEST_SEED)[0]  # the same seed reproduces it
    others = [replay_actions(env, rec.action, TEST_SEED + 100 + k)[0] for k in range(4)]
    assert sum(others) <= 1, others


@pytest.mark.parametrize("task", TASKS)
def test_gym_ids_are_v1_and_pass_check_env(task):
    gid = sim.gym_id(task)
    assert gid.endswith("-v1") and gid in gym.registry
    assert gid.replace("-v1", "-v0") not in gym.registry
    e = gym.make(gid)
    try:
        with warnings.catch_warnings():
            # the checker's advice on unbounded observations and unnormalised actions: by design
            warnings.filterwarnings("ignore", message=".*(infinity|symmetric and normalized).*")
            check_env(e.unwrapped, skip_render_check=True)
    finally:
        e.close()

"""The per-episode task figures of `manidp.eval.task_metrics`, in records and summaries."""

from dataclasses import replace

import numpy as np
import pytest
import torch

from manidp.eval.policy_eval import EVAL_SEED, FPS, EvalConfig, evaluate_policy, load_records
from manidp.eval.task_metrics import EffortProbe, episode_task_metrics
from manidp.learning.spd_gmm import SPDGMM
from manidp.manipulability import tci
from manidp.sim.env import BimanualEnv
from manidp.sim.experts import make_expert
from manidp.sim.rollout import run_episode
from manidp.spd.mandel import mandel
from tests.eval.test_policy_eval import POSTURE, TASK, ExpertPolicy, IdlePolicy, register_task
from tests.sim.conftest import TouchBall


@pytest.fixture
def task():
    register_task()
    yield TASK


def _expert_episode(task_cls=TouchBall):
    env = BimanualEnv(task_cls())
    probe = EffortProbe(env)
    effort = []
    expert = make_expert(TASK, posture=POSTURE)

    def act(obs):
        effort.append(probe())
        return expert(obs)

    rec = run_episode(env, act, EVAL_SEED)
    return env, rec, np.asarray(effort)


def test_effort_reads_the_arm_actuators_torque_over_its_limit():
    env = BimanualEnv(TouchBall())
    try:
        env.reset(seed=EVAL_SEED)
        probe = EffortProbe(env)
        effort = probe()
        m = env.model
        targets = [m.joint(m.actuator_trnid[i, 0]).name for i in range(m.nu)]
        arm = [i for i, n in enumerate(targets) if "finger" not in n]
        assert len(arm) == 12
        expected = np.max(np.abs(env.data.actuator_force[arm]) / np.abs(m.actuator_forcerange[arm, 1]))
        assert effort == pytest.approx(float(expected)) and 0.0 < effort < 0.25  # gravity only, at rest
    finally:
        env.close()


def test_margin_tci_and_fig6_vectors_recomputed_from_the_episode(tmp_path, task):
    env, rec, _ = _expert_episode()
    try:
        t = torch.arange(len(rec.bme), dtype=torch.float64) / FPS
        profile = SPDGMM(n_components=3).fit(t, torch.from_numpy(rec.bme))
        out = evaluate_policy(
            lambda: ExpertPolicy(profile=profile),
            EvalConfig(task=task, episodes=1, out=tmp_path / "all", push_effort=0.0, plot=False),
            progress=False,
        )
        r = load_records(tmp_path / "all")[0]
        info = env.task.info
        ratios = env.transmission_ratios(rec.qpos).numpy()  # (T, k)
        margin = (ratios / np.asarray(info.demands)).min(-1)
        assert r["push_steps"] == len(rec.bme)  # push_effort 0: every step counts
        assert r["capacity_margin"] == pytest.approx(float(margin.mean()))
        assert r["capacity_margin_min"] == pytest.approx(float(margin.min()))
        shape = tci(torch.from_numpy(rec.bme), info.directions, info.kinds)
        assert r["tci_normalized"] == pytest.approx(float(shape.mean()))
        assert np.allclose(r["bme_final"], mandel(torch.from_numpy(rec.bme[-1])).numpy())
        desired = profile.regress(t[-1:])[0][0]
        assert np.allclose(r["bme_desired"], mandel(torch.as_tensor(desired)).numpy())
        assert out["capacity_margin_mean"] == pytest.approx(r["capacity_margin"])
        assert out["pushing_episodes"] == out["task_metric_episodes"] == 1
        # the default threshold keeps only pushing steps: an idle policy pushes nowhere
        idle = evaluate_policy(
            IdlePolicy, EvalConfig(task=task, episodes=1, out=tmp_path / "idle"), progress=False
        )
        ri = load_records(tmp_path / "idle")[0]
        assert ri["push_steps"] == 0 and ri["capacity_margin"] is None and ri["bme_desired"] is None
        assert idle["pushing_episodes"] == 0 and idle["capacity_margin_mean"] is None
    finally:
        env.close()


def test_margin_exceeds_one_exactly_where_capacity_exceeds_demand():
    env, rec, effort = _expert_episode()
    try:
        capacity = env.transmission_ratios(rec.qpos).numpy()[:, 0]  # m/s along the one direction
        cls_low = type(
            "Easy", (TouchBall,), {"info": replace(TouchBall.info, demands=(0.5 * capacity.min(),))}
        )
        cls_high = type(
            "Hard", (TouchBall,), {"info": replace(TouchBall.info, demands=(2.0 * capacity.max(),))}
        )
        every = np.ones_like(effort)
        for cls, above in ((cls_low, True), (cls_high, False)):
            other = BimanualEnv(cls())
            try:
                m = episode_task_metrics(other, rec.qpos, rec.bme, every)
            finally:
                other.close()
            assert (m.capacity_margin_min > 1.0) if above else (m.capacity_margin < 1.0)
        low = episode_task_metrics(env, rec.qpos, rec.bme, every).capacity_margin
        assert low == pytest.approx(float((capacity / TouchBall.info.demands[0]).mean()))
        none = episode_task_metrics(env, rec.qpos, rec.bme, np.zeros_like(effort))
        assert none.push_steps == 0 and none.capacity_margin is None and len(none.bme_final) == 6
    finally:
        env.close()

"""Closed-loop policy evaluation over fixed seeds, on the small TouchBall task of tests/sim (30 steps)."""

import functools
import json
import math

import numpy as np
import pytest
import torch

from manidp.errors import InvalidInputError, ShapeError
from manidp.eval.policy_eval import EVAL_SEED, FPS, EvalConfig, evaluate_policy, load_records
from manidp.learning.spd_gmm import SPDGMM
from manidp.sim.env import BimanualEnv
from manidp.sim.experts import make_expert
from manidp.sim.rollout import run_episode
from manidp.sim.tasks import TASKS
from tests.sim.conftest import TouchBall

TASK = "touch_ball"
POSTURE = 0.1  # a fixed posture: the expert's result depends on the episode seed only


def register_task() -> None:
    TASKS.setdefault(TASK, TouchBall)


@pytest.fixture
def task():
    added = TASK not in TASKS
    register_task()
    yield TASK
    if added:
        TASKS.pop(TASK, None)


class ExpertPolicy:
    """The scripted expert behind the policy API, with an optional BME profile."""

    name = "expert"

    def __init__(self, profile=None, noise: float = 0.0):
        self.expert = make_expert(TASK, posture=POSTURE)
        self.profile, self.noise, self.resets = profile, noise, 0

    def reset(self):
        self.expert.reset()
        self.resets += 1

    def select_action(self, obs, generator=None):
        action = self.expert(obs)
        if self.noise:  # randomness from the evaluation's generator only
            action = action + self.noise * torch.randn(14, generator=generator, dtype=torch.float64).numpy()
        return action


class IdlePolicy:
    name = "idle"

    def reset(self):
        pass

    def select_action(self, obs, generator=None):
        return obs["qpos"].copy()


class BadShapePolicy(IdlePolicy):
    name = "bad"

    def select_action(self, obs, generator=None):
        return np.zeros(7)


def make_noisy_expert():
    """Module level, so spawned workers can unpickle it; registers the test task there too."""
    register_task()
    return ExpertPolicy(noise=0.002)


def without_wall(records):
    return sorted(({k: v for k, v in r.items() if k != "wall_s"} for r in records), key=lambda r: r["seed"])


def test_expert_succeeds_idle_fails_and_outputs_are_written(tmp_path, task):
    out = tmp_path / "expert"
    cfg = EvalConfig(task=task, episodes=2, out=out, video=1, image_size=(48, 64))
    summary = evaluate_policy(ExpertPolicy, cfg, progress=False)
    assert summary["msr"] == 1.0 and summary["successes"] == 2 and summary["episodes"] == 2
    assert summary["policy"] == "expert" and summary["task"] == task
    assert summary["seeds"] == [EVAL_SEED, EVAL_SEED + 1]
    assert 0.0 < summary["tci_mean"] <= 1.0 and summary["tci_std"] >= 0.0
    assert summary["bme_distance_mean"] is None and summary["mra"] is None  # no profile
    assert json.loads((out / "summary.json").read_text()) == summary
    records = load_records(out)
    assert [r["seed"] for r in records] == summary["seeds"]
    for r in records:
        assert r["success"] is True and r["steps"] == 30 and r["bme_distance"] is None
        assert 0.1 <= r["difficulty"] <= 0.2 and r["wall_s"] > 0
    assert [p.name for p in (out / "videos").iterdir()] == [f"episode_{EVAL_SEED}.mp4"]
    assert (out / "videos" / f"episode_{EVAL_SEED}.mp4").stat().st_size > 1000
    assert (out / "summary.png").stat().st_size > 1000

    idle = evaluate_policy(
        IdlePolicy, EvalConfig(task=task, episodes=2, out=tmp_path / "idle"), progress=False
    )
    assert idle["msr"] == 0.0 and idle["policy"] == "idle"


def test_runs_are_reproducible_and_resume_keeps_the_first_records(tmp_path, task):
    a, b = tmp_path / "a", tmp_path / "b"
    evaluate_policy(make_noisy_expert, EvalConfig(task=task, episodes=2, out=a), progress=False)
    evaluate_policy(make_noisy_expert, EvalConfig(task=task, episodes=2, out=b), progress=False)
    assert without_wall(load_records(a)) == without_wall(load_records(b))
    lines = (a / "episodes.jsonl").read_text().splitlines()

    made = []

    def counting():
        made.append(make_noisy_expert())
        return made[-1]

    summary = evaluate_policy(counting, EvalConfig(task=task, episodes=3, out=a), progress=False)
    assert made[0].resets == 1  # only the new seed ran
    after = (a / "episodes.jsonl").read_text().splitlines()
    assert after[:2] == lines and len(after) == 3  # the first records are kept verbatim
    assert summary["episodes"] == 3 and summary["seeds"][-1] == EVAL_SEED + 2

    with (a / "episodes.jsonl").open("a") as f:
        f.write('{"seed": 30003, "succ')  # a run killed while writing a line
    evaluate_policy(counting, EvalConfig(task=task, episodes=3, out=a), progress=False)
    assert made[1].resets == 0 and (a / "episodes.jsonl").read_text().splitlines() == after

    with pytest.raises(InvalidInputError, match="seed_base"):
        evaluate_policy(
            make_noisy_expert, EvalConfig(task=task, episodes=2, out=a, seed_base=5), progress=False
        )
    for other in (IdlePolicy, functools.partial(ExpertPolicy, noise=0.002)):  # another name / label
        label = None if other is IdlePolicy else "expert, other noise"
        with pytest.raises(InvalidInputError, match="policy"):
            evaluate_policy(other, EvalConfig(task=task, episodes=2, out=a, label=label), progress=False)


def test_parallel_workers_give_the_serial_records(tmp_path, task):
    serial = EvalConfig(task=task, episodes=2, out=tmp_path / "serial", plot=False)
    parallel = EvalConfig(task=task, episodes=2, out=tmp_path / "parallel", workers=2, plot=False)
    s = evaluate_policy(make_noisy_expert, serial, progress=False)
    p = evaluate_policy(make_noisy_expert, parallel, progress=False)
    assert without_wall(load_records(serial.out)) == without_wall(load_records(parallel.out))
    assert s["msr"] == p["msr"] and s["tci_mean"] == p["tci_mean"]


def test_clear_errors(tmp_path, task):
    with pytest.raises(ShapeError, match=r"'bad'.*shape \(7,\).*expected shape \(14,\)"):
        evaluate_policy(
            BadShapePolicy, EvalConfig(task=task, episodes=1, out=tmp_path / "bad"), progress=False
        )
    with pytest.raises(InvalidInputError, match="unknown task 'no_such_task'"):
        evaluate_policy(IdlePolicy, EvalConfig(task="no_such_task", out=tmp_path / "x"), progress=False)
    with pytest.raises(InvalidInputError, match="select_action"):
        evaluate_policy(object, EvalConfig(task=task, out=tmp_path / "y"), progress=False)


def test_bme_distance_to_the_policys_own_profile(tmp_path, task):
    env = BimanualEnv(task)
    try:
        rec = run_episode(env, make_expert(task, posture=POSTURE), EVAL_SEED)
    finally:
        env.close()
    t = torch.arange(len(rec.bme), dtype=torch.float64) / FPS
    bme = torch.from_numpy(rec.bme)
    own = SPDGMM(n_components=5).fit(t, bme)
    doubled = SPDGMM(n_components=5).fit(t, 2.0 * bme)  # d^2(2B, B) = 3 ln(2)^2 for 3x3 matrices

    close = evaluate_policy(
        lambda: ExpertPolicy(profile=own),
        EvalConfig(task=task, episodes=1, out=tmp_path / "own"),
        progress=False,
    )
    far = evaluate_policy(
        lambda: ExpertPolicy(profile=doubled),
        EvalConfig(task=task, episodes=1, out=tmp_path / "doubled"),
        progress=False,
    )
    assert 0.0 <= close["bme_distance_mean"] < 0.02
    assert close["mra"] == pytest.approx(math.exp(-close["bme_distance_mean"]))
    assert far["bme_distance_mean"] == pytest.approx(3 * math.log(2.0) ** 2, abs=0.1)
    assert load_records(tmp_path / "own")[0]["bme_distance"] == close["bme_distance_mean"]


class JumpPolicy(IdlePolicy):
    """Commands every arm joint 0.5 rad away from where it is: a jump the step limit must cut."""

    name = "jump"

    def select_action(self, obs, generator=None):
        a = obs["qpos"].copy()
        a[[0, 1, 2, 3, 4, 5, 7, 8, 9, 10, 11, 12]] += 0.5
        return a


def test_safety_limits_are_applied_and_recorded(tmp_path, task):
    from manidp.policies.safety import SafetyLimits

    limits = SafetyLimits.for_robot("aloha", max_step=0.17).to_dict()
    cfg = EvalConfig(task=task, episodes=2, out=tmp_path / "jump", safety=limits, plot=False)
    summary = evaluate_policy(JumpPolicy, cfg, progress=False)
    records = load_records(tmp_path / "jump")
    for r in records:  # the first jump is cut from 0.5 rad to 0.17, so the action moves 0.33 less
        assert 1 <= r["safety_step_limited_steps"] <= r["steps"]
        assert r["safety_largest_change"] >= 0.33 - 1e-9
    assert summary["safety_episodes_limited"] == 2
    assert summary["safety_step_limited_steps"] == sum(r["safety_step_limited_steps"] for r in records)
    plain = evaluate_policy(IdlePolicy, EvalConfig(task=task, episodes=1, out=tmp_path / "p"), progress=False)
    assert (
        "safety_episodes_limited" not in plain
        and "safety_clipped_steps" not in load_records(tmp_path / "p")[0]
    )
    with pytest.raises(InvalidInputError, match="safety"):  # a folder evaluated without limits stays so
        evaluate_policy(
            IdlePolicy, EvalConfig(task=task, episodes=1, out=tmp_path / "p", safety=limits), progress=False
        )


def test_safety_refuses_a_reading_far_outside_and_keeps_actions_within_limits(tmp_path, task, monkeypatch):
    """The limits are narrowed so that the start posture lies beyond one joint's upper limit. 0.5 rad
    beyond (more than the step limit): the evaluation stops with one line naming the step, the seed
    and the joint (the old code stepped from the reading and sent actions beyond the limit). 0.1 rad
    beyond: every action the environment receives lies within the limits, and the records count the
    steps whose reading was outside."""
    from manidp.policies.safety import SafetyLimits
    from manidp.sim.env import BimanualEnv

    env = BimanualEnv(task)
    q0, _ = env.reset(seed=EVAL_SEED)
    env.close()
    base = SafetyLimits.for_robot("aloha", max_step=0.17)

    def narrowed(by):
        upper = list(base.upper)
        upper[1] = float(q0["qpos"][1]) - by
        return SafetyLimits(base.lower, tuple(upper), 0.17)

    sent = []
    original = BimanualEnv.check_action
    monkeypatch.setattr(
        BimanualEnv, "check_action", lambda self, a: sent.append(np.array(a)) or original(self, a)
    )
    far = EvalConfig(task=task, episodes=1, out=tmp_path / "far", safety=narrowed(0.5).to_dict(), plot=False)
    with pytest.raises(InvalidInputError, match=r"safety at step 0 of seed 30000: the measured qpos\[1\]"):
        evaluate_policy(JumpPolicy, far, progress=False)
    assert not sent
    limits = narrowed(0.1)
    cfg = EvalConfig(task=task, episodes=1, out=tmp_path / "out", safety=limits.to_dict(), plot=False)
    summary = evaluate_policy(JumpPolicy, cfg, progress=False)
    lo, hi = np.asarray(limits.lower), np.asarray(limits.upper)
    assert len(sent) >= 30 and all(np.all((lo <= a) & (a <= hi)) for a in sent)
    assert summary["safety_qpos_outside_steps"] >= 1

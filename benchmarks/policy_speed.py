"""Per policy: training-step time at batch 64 and `select_action` latency at batch 1, CPU, side by side.

    python benchmarks/policy_speed.py [--repeats 20] [--threads 1] [--preset cpu] [--json]

Every method sees box lifting's state observations (qpos 14, BME 3x3 -> 6, object state 7) with two
observation steps and predicts 16-step chunks of 14 actions (untrained weights: the time does not
depend on them). A training step is `compute_loss` on a batch of 64 windows + backward + the
optimiser step the trainer uses (AdamW, fused); methods without gradient training show "-".
`select_action` is timed from a fresh `reset()`, so every timed call samples a new chunk (the worst
case of the control loop; the other n_action_steps - 1 calls only pop the queue), and its mean
over n_action_steps consecutive calls is given too. Rounds interleave the methods so that drifts of
this shared machine hit all alike; medians of wall-clock times.

Methods are rows of METHODS: a function that builds a `Subject` (a policy, its training step and
its sampling). "dp" and "manidp" share one network; ManiDP's select_action runs the
manipulability-guided sampler (BAM against an SPD-GMR profile, the compiled cost kernel).
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import torch

from manidp.data.normalizer import MinMaxNormalizer
from manidp.robot import DualArm

OBJECT_DIM, N_OBS, HORIZON, BATCH = 7, 2, 16, 64


@dataclass
class Subject:
    """What is timed for one method; `train_step` is None for methods fitted without gradients."""

    policy: object
    train_step: Callable[[], None] | None
    observation: dict


def _arm_and_data(seed: int = 0):
    arm = DualArm.aloha()
    home = arm.home.numpy()
    rng = np.random.default_rng(seed)
    q = home + rng.normal(0, 0.2, size=(60, 14))
    return arm, home, q


def _normalizers(home: np.ndarray) -> dict[str, MinMaxNormalizer]:
    span = np.full(14, 0.5)
    return {
        "action": MinMaxNormalizer(home - span, home + span),
        "qpos": MinMaxNormalizer(home - span, home + span),
        "bme_log": MinMaxNormalizer(np.full(6, -5.0), np.full(6, 1.0)),
        "object_state": MinMaxNormalizer(np.full(OBJECT_DIM, -1.0), np.full(OBJECT_DIM, 1.0)),
    }


def _training_batch(
    q: np.ndarray, seed: int = 1, n_obs: int = N_OBS, horizon: int = HORIZON
) -> dict[str, torch.Tensor]:
    """A batch of 64 windows in the layout of `manidp.data.EpisodeWindows`."""
    g = torch.Generator().manual_seed(seed)
    base = torch.as_tensor(q[:horizon], dtype=torch.float32)
    return {
        "obs/qpos": base[None, :n_obs] + 0.05 * torch.randn(BATCH, n_obs, 14, generator=g),
        "obs/bme_log": torch.randn(BATCH, n_obs, 6, generator=g) - 2.0,
        "obs/object_state": 0.3 * torch.randn(BATCH, n_obs, OBJECT_DIM, generator=g),
        "action": base[None] + 0.05 * torch.randn(BATCH, horizon, 14, generator=g),
    }


def _observation(arm: DualArm, q: np.ndarray) -> dict:
    """One environment observation (the keys of `manidp.sim` environments)."""
    return {
        "qpos": q[0],
        "bme": arm.bam(torch.from_numpy(q[0])).numpy(),
        "object_state": np.zeros(OBJECT_DIM),
    }


def _gradient_step(policy, batch: dict[str, torch.Tensor]) -> Callable[[], None]:
    optimizer = torch.optim.AdamW(policy.model.parameters(), lr=1e-4, weight_decay=1e-5, fused=True)
    gen = torch.Generator().manual_seed(0)

    def step() -> None:
        loss = policy.compute_loss(batch, gen)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    return step


_SHARED: dict[str, object] = {}  # dp and manidp share one network, as their checkpoints do


def _diffusion(preset: str):
    if "dp" not in _SHARED:
        from manidp.policies.diffusion import DiffusionConfig, DiffusionPolicy

        _, home, _ = _arm_and_data()
        obs_dims = {"qpos": 14, "bme_log": 6, "object_state": OBJECT_DIM}
        torch.manual_seed(0)
        _SHARED["dp"] = DiffusionPolicy(DiffusionConfig.preset(preset, obs_dims=obs_dims), _normalizers(home))
    return _SHARED["dp"]


def dp(preset: str) -> Subject:
    arm, _, q = _arm_and_data()
    policy = _diffusion(preset)
    return Subject(policy, _gradient_step(policy, _training_batch(q)), _observation(arm, q))


def manidp(preset: str) -> Subject:
    from manidp.learning import SPDGMM
    from manidp.policies.guidance import GuidanceConfig
    from manidp.policies.manidp import ManiDPPolicy

    arm, _, q = _arm_and_data()
    profile = SPDGMM(5).fit(np.arange(len(q)) * 0.1, arm.bam(torch.from_numpy(q)).numpy())
    policy = ManiDPPolicy.from_diffusion(_diffusion(preset), profile, "aloha", GuidanceConfig(kind="bam"))
    # training is the diffusion policy's own (the same network and loss)
    return Subject(policy, _gradient_step(policy, _training_batch(q)), _observation(arm, q))


def act(preset: str) -> Subject:
    from manidp.policies.act import ACTConfig, ACTPolicy

    arm, home, q = _arm_and_data()
    torch.manual_seed(0)
    config = ACTConfig.preset(preset, obs_dims={"qpos": 14, "bme_log": 6, "object_state": OBJECT_DIM})
    policy = ACTPolicy(config, _normalizers(home))
    window = config.window_kwargs()
    batch = _training_batch(q, n_obs=window["n_obs_steps"], horizon=window["horizon"])
    return Subject(policy, _gradient_step(policy, batch), _observation(arm, q))


def gmr(preset: str) -> Subject:
    """GMM-GMR is fitted by EM (no gradient step); its fit time is in fit_summary.json."""
    from manidp.policies.gmr import fit_gmr_policy

    arm, _, q = _arm_and_data()
    demos = [q + 0.01 * k for k in range(5)]
    return Subject(fit_gmr_policy(demos, 5), None, _observation(arm, q))


METHODS: dict[str, Callable[[str], Subject]] = {"dp": dp, "manidp": manidp, "act": act, "gmr": gmr}


def _steps_per_chunk(policy) -> int:
    """Calls of the control loop per sampled chunk (GMR looks its trajectory up: 8, as DP)."""
    return getattr(policy.config, "n_action_steps", 8)


def _parameters(policy) -> int:
    """Trainable weights, or the mixture's numbers for GMM-GMR."""
    if hasattr(policy, "model"):
        return sum(p.numel() for p in policy.model.parameters())
    return sum(int(v.numel()) for v in policy.gmm.state_tensors().values())


def _timed(fn: Callable[[], None]) -> tuple[float, float]:
    """(wall-clock, thread CPU time) of one call, in seconds."""
    wall, cpu = time.perf_counter(), time.thread_time()
    fn()
    return time.perf_counter() - wall, time.thread_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--repeats", type=int, default=20, help="interleaved rounds timed (default 20)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--methods", nargs="+", default=list(METHODS), choices=list(METHODS))
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    subjects = {name: METHODS[name](args.preset) for name in args.methods}

    def select(s: Subject) -> None:
        s.policy.reset()
        s.policy.select_action(s.observation, torch.Generator().manual_seed(0))

    def control_loop(s: Subject) -> None:
        s.policy.reset()
        gen = torch.Generator().manual_seed(0)
        for _ in range(_steps_per_chunk(s.policy)):
            s.policy.select_action(s.observation, gen)

    for s in subjects.values():  # warm-up: oneDNN primitives, the compiled guidance kernel
        select(s)
        if s.train_step is not None:
            s.train_step()
    times: dict[str, dict[str, list[tuple[float, float]]]] = {
        name: {"train": [], "select": [], "loop": []} for name in subjects
    }
    names = list(subjects)
    for r in range(args.repeats):
        for name in names if r % 2 == 0 else names[::-1]:
            s = subjects[name]
            if s.train_step is not None:
                times[name]["train"].append(_timed(s.train_step))
            times[name]["select"].append(_timed(lambda s=s: select(s)))
            n = _steps_per_chunk(s.policy)
            times[name]["loop"].append(tuple(v / n for v in _timed(lambda s=s: control_loop(s))))

    def med(v: list[tuple[float, float]], clock: int = 0) -> float | None:
        return 1e3 * statistics.median(x[clock] for x in v) if v else None

    report = {
        "threads": torch.get_num_threads(),
        "preset": args.preset,
        "train_batch": BATCH,
        "repeats": args.repeats,
        "methods": {
            name: {
                "parameters": _parameters(subjects[name].policy),
                "train_step_ms": med(t["train"]),
                "train_step_thread_ms": med(t["train"], 1),
                "select_action_chunk_ms": med(t["select"]),
                "select_action_chunk_thread_ms": med(t["select"], 1),
                "select_action_mean_ms": med(t["loop"]),
            }
            for name, t in times.items()
        },
    }
    if args.json:
        print(json.dumps(report, indent=2))
        return
    print(
        f"preset {args.preset}, {report['threads']} thread(s), CPU, medians of {args.repeats} interleaved "
        f"rounds; training at batch {BATCH}, select_action at batch 1"
    )
    print("(ms; wall-clock, and in brackets this thread's CPU time, which a loaded machine inflates less)")
    header = f"{'method':8s} {'parameters':>11s} {'train step':>18s} {'select, new chunk':>20s}"
    print(header + f" {'select, loop mean':>18s}")
    for name, row in report["methods"].items():
        train = "-"
        if row["train_step_ms"] is not None:
            train = f"{row['train_step_ms']:.1f} ({row['train_step_thread_ms']:.1f})"
        select = f"{row['select_action_chunk_ms']:.1f} ({row['select_action_chunk_thread_ms']:.1f})"
        print(
            f"{name:8s} {row['parameters']:>11,d} {train:>18s} {select:>20s}"
            f" {row['select_action_mean_ms']:>18.2f}"
        )


if __name__ == "__main__":
    main()

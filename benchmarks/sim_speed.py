"""Simulation speed of every task in `manidp.sim.TASKS`: whole episodes of the compatible expert, on
one thread, without a camera and with one 240x320 camera rendered per step, beside gym-aloha's own.

    python benchmarks/sim_speed.py [--episodes 2] [--tasks box_lifting ...] [--json]

Each task runs `--episodes` whole episodes of its compatible expert (seeds 0, 1, ...; contacts,
grasps and the expert's IK planning as in demonstration recording). Per task and camera setting it
reports the mean wall-clock seconds of an episode, the episode's simulated seconds (episode_steps
control steps of 0.1 s, each 50 physics steps of 0.002 s) and `real_time_factor`, simulated over
wall-clock time (the issue asks at least 5 for the new tasks), and the same against the process's
CPU time (`cpu_real_time_factor`, less sensitive to other load on a shared machine). gym-aloha's
AlohaInsertion-v0 steps at 50 Hz (10 physics steps of 0.002 s), so its physics steps per second are
printed for comparison.
CPU wall-clock figures on this machine; rendering through EGL offscreen.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np
import torch

from manidp import sim
from manidp.sim.env import CONTROL_DT

CAMERA_SETTINGS = (("no_camera", ()), ("one_camera", ("angle",)))


def episode_seconds(task: str, cameras: tuple[str, ...], episodes: int) -> tuple[float, float, bool]:
    """Mean wall-clock and CPU seconds of one whole compatible-expert episode (reset included) and
    whether every episode succeeded."""
    env = sim.make(task, cameras=cameras)
    walls, cpus, ok = [], [], True
    try:
        for seed in range(episodes):
            start, cpu = time.perf_counter(), time.process_time()
            obs, info = env.reset(seed=seed)
            expert = sim.make_expert(task, posture="compatible", seed=seed)
            for _ in range(env.task.info.episode_steps):
                obs, _, _, _, info = env.step(expert(obs))
            walls.append(time.perf_counter() - start)
            cpus.append(time.process_time() - cpu)
            ok = ok and bool(info["success"])
    finally:
        env.close()
    return float(np.mean(walls)), float(np.mean(cpus)), ok


def gym_aloha_rates(steps: int) -> dict[str, float | str]:
    """gym-aloha's insertion task stepped with zero actions: steps and physics steps per second."""
    out: dict[str, float | str] = {}
    try:
        import gym_aloha  # noqa: F401
        import gymnasium as gym
    except ImportError as err:
        return {"gym_aloha": f"unavailable ({type(err).__name__})"}
    for obs_type in ("state", "pixels"):  # "pixels" renders one 480x640 camera per step
        try:
            env = gym.make("gym_aloha/AlohaInsertion-v0", obs_type=obs_type)
            env.reset(seed=0)
            action = np.zeros(env.action_space.shape)
            env.step(action)
            start = time.perf_counter()
            for _ in range(steps):
                env.step(action)
            sps = steps / (time.perf_counter() - start)
            out[f"gym_aloha_insertion_{obs_type}_steps_per_s"] = sps
            out[f"gym_aloha_insertion_{obs_type}_physics_steps_per_s"] = sps * 10
            env.close()
        except Exception as err:  # gym-aloha does not implement every obs_type: say which
            out[f"gym_aloha_insertion_{obs_type}"] = f"unavailable ({type(err).__name__})"
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--episodes", type=int, default=2, help="episodes per task and setting")
    parser.add_argument("--tasks", nargs="+", default=sorted(sim.TASKS), help="default: every task")
    parser.add_argument("--aloha-steps", type=int, default=100, help="gym-aloha steps (0: skip it)")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    if args.episodes < 1:
        parser.error(f"--episodes must be at least 1, got {args.episodes}")
    torch.set_num_threads(1)
    report: dict[str, dict | float | str] = {}
    for task in args.tasks:
        sim_s = sim.TASKS[task].info.episode_steps * CONTROL_DT
        row: dict[str, float | bool] = {"episode_sim_s": sim_s}
        for name, cameras in CAMERA_SETTINGS:
            wall, cpu, ok = episode_seconds(task, cameras, args.episodes)
            row[f"{name}_episode_wall_s"] = wall
            row[f"{name}_real_time_factor"] = sim_s / wall
            row[f"{name}_cpu_real_time_factor"] = sim_s / cpu
            row[f"{name}_all_succeeded"] = ok
        report[task] = row
    if args.aloha_steps > 0:
        report.update(gym_aloha_rates(args.aloha_steps))
    if args.json:
        print(json.dumps(report, indent=2))
        return
    head = ("sim s", "wall s", "x real", "x real cpu", "wall s cam", "x real cam", "x cpu cam")
    print(f"{'task':18s} " + " ".join(f"{h:>10s}" for h in head))
    for task in args.tasks:
        r = report[task]
        cols = [r["episode_sim_s"]] + [
            r[f"{name}_{key}"]
            for name, _ in CAMERA_SETTINGS
            for key in ("episode_wall_s", "real_time_factor", "cpu_real_time_factor")
        ]
        print(f"{task:18s} " + " ".join(f"{c:10.2f}" for c in cols))
    for key, value in report.items():
        if key not in args.tasks:
            print(f"{key:45s} {value:.1f}" if isinstance(value, float) else f"{key:45s} {value}")


if __name__ == "__main__":
    main()

"""Environment steps per second of every task in `manidp.sim.TASKS`, without and with one 240x320
camera, beside gym-aloha's own.

    python benchmarks/sim_speed.py [--steps 50] [--tasks box_lifting ...] [--json]

Each task is stepped with its compatible expert from seed 0 (contacts and grasps as in use), so
`real_time_factor` (simulated / wall-clock time) is what demonstration recording sees. One manidp
step is 0.1 s of simulated time (50 physics steps of 0.002 s); gym-aloha's
AlohaInsertion-v0 steps at 50 Hz (10 physics steps of 0.002 s), so physics steps per second are
printed too. CPU wall-clock figures on this machine; rendering through EGL offscreen.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

from manidp import sim


def rate(step, n: int) -> float:
    step()
    start = time.perf_counter()
    for _ in range(n):
        step()
    return n / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--steps", type=int, default=50)
    parser.add_argument("--tasks", nargs="+", default=sorted(sim.TASKS), help="default: every task")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args()
    report: dict[str, float | str] = {}
    for task in args.tasks:
        for name, cameras in (("no_camera", ()), ("one_camera", ("top",))):
            env = sim.make(task, cameras=cameras)
            obs, _ = env.reset(seed=0)
            expert = sim.make_expert(task, posture="compatible", seed=0)
            state = {"obs": obs, "left": env.task.info.episode_steps}

            def step(env=env, expert=expert, state=state) -> None:
                if state["left"] == 0:  # a new episode when one ends
                    state["obs"], _ = env.reset(seed=0)
                    expert.reset()
                    state["left"] = env.task.info.episode_steps
                state["obs"] = env.step(expert(state["obs"]))[0]
                state["left"] -= 1

            sps = rate(step, args.steps)
            report[f"{task}_{name}_steps_per_s"] = sps
            report[f"{task}_{name}_real_time_factor"] = sps * 0.1
            env.close()
    import gym_aloha  # noqa: F401
    import gymnasium as gym

    for obs_type in ("state", "pixels"):  # "pixels" renders one 480x640 camera per step
        try:
            env = gym.make("gym_aloha/AlohaInsertion-v0", obs_type=obs_type)
            env.reset(seed=0)
            action = np.zeros(env.action_space.shape)
            sps = rate(lambda env=env, action=action: env.step(action), args.steps)
            report[f"gym_aloha_insertion_{obs_type}_steps_per_s"] = sps
            report[f"gym_aloha_insertion_{obs_type}_physics_steps_per_s"] = sps * 10
            env.close()
        except Exception as err:  # gym-aloha does not implement every obs_type: say which
            report[f"gym_aloha_insertion_{obs_type}"] = f"unavailable ({type(err).__name__})"
    if args.json:
        print(json.dumps(report, indent=2))
        return
    for key, value in report.items():
        print(f"{key:45s} {value:.1f}" if isinstance(value, float) else f"{key:45s} {value}")


if __name__ == "__main__":
    main()

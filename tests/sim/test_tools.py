import json
from pathlib import Path

import h5py
import numpy as np
import pytest

from manidp.cli import main
from manidp.errors import InvalidInputError
from manidp.sim.demos import DemoConfig, existing_episodes, generate_demos
from manidp.sim.validate import RandomWalk, ValidationConfig, validate_task
from manidp.viz.sweep import plot_posture_sweep

KEYS = (
    "/observations/qpos",
    "/observations/qvel",
    "/action",
    "/observations/object_state",
    "/observations/bme",
    "/observations/tci",
)
ATTRS = ("task", "seed", "success", "difficulty", "posture", "fps")


def test_demos_are_successful_complete_and_resumable(tmp_path, touch_ball_task):
    summary = generate_demos(DemoConfig(task=touch_ball_task, n=2, out=tmp_path))
    assert summary["episodes"] == 2
    files = sorted(tmp_path.glob("episode_*.hdf5"))
    assert len(files) == 2
    for path in files:
        with h5py.File(path) as f:
            assert all(k in f for k in KEYS) and all(a in f.attrs for a in ATTRS)
            assert bool(f.attrs["success"]) and f["/observations/qpos"].shape == (30, 14)
            assert f["/observations/bme"].shape == (30, 3, 3)
    before = {p: p.read_bytes() for p in files}
    generate_demos(DemoConfig(task=touch_ball_task, n=3, out=tmp_path))
    after = existing_episodes(tmp_path)
    assert len(after) == 3 and all(before[p] == p.read_bytes() for p in files)
    assert after[2][1] > after[1][1]  # the resumed run continued after the last seed


def test_validation_report_and_replay(touch_ball_task):
    result = validate_task(ValidationConfig(task=touch_ball_task, episodes=3, replays=2), progress=False)
    for key in ("compatible", "incompatible", "idle", "random_walk", "replay"):
        assert 0.0 <= result[key] <= 1.0 and key in result["tci"]
    assert result["idle"] == 0.0 and result["compatible"] == 1.0
    assert "posture_sweep" not in result  # the mechanism checks run only when asked for
    assert (
        result["replay"] == result["replay_recorded"] == 1.0
    )  # open-loop replay from the same seed reproduces the outcome


def test_render_replays_an_episode(tmp_path, capsys, touch_ball_task):
    generate_demos(DemoConfig(task=touch_ball_task, n=1, out=tmp_path))
    video = tmp_path / "episode.mp4"
    assert (
        main(
            [
                "render",
                str(tmp_path / "episode_0000.hdf5"),
                "--out",
                str(video),
                "--height",
                "96",
                "--width",
                "128",
            ]
        )
        == 0
    )
    assert video.stat().st_size > 1000
    assert "replay success True (recorded True)" in capsys.readouterr().out
    with h5py.File(tmp_path / "episode_0000.hdf5") as f:
        assert np.isfinite(f["/observations/tci"][:]).all()


def test_random_walk_steps_from_the_start_posture_inside_the_action_space():
    low, high = np.full(14, -1.0), np.full(14, 1.0)
    low[[6, 13]] = 0.0
    start = {"qpos": np.zeros(14)}
    walk, again = RandomWalk(low, high, seed=3), RandomWalk(low, high, seed=3)
    path = np.array([walk(start) for _ in range(400)])
    np.testing.assert_array_equal(path, [again(start) for _ in range(400)])  # seeded per episode
    assert not np.array_equal(path, [RandomWalk(low, high, seed=4)(start) for _ in range(400)][:400])
    assert (path >= low).all() and (path <= high).all() and (path[:, [6, 13]] == 0.0).any()
    steps = np.diff(path[:20], axis=0)[:, :6]  # away from the bounds: normal steps of 0.05
    assert 0.03 < steps.std() < 0.07 and np.abs(path[0]).max() < 0.3


def test_validate_task_command_writes_the_mechanism_checks_and_the_sweep_picture(
    tmp_path, capsys, touch_ball_task
):
    out = tmp_path / "validation" / "touch.json"
    args = ["validate-task", touch_ball_task, "--episodes", "1", "--replays", "1", "--mechanism"]
    assert main([*args, "--sweep-seeds", "1", "--out", str(out)]) == 0
    result = json.loads(out.read_text())
    sweep = result["posture_sweep"]
    assert sweep["postures"] == [round(0.1 * i, 1) for i in range(11)] and sweep["seeds"] == 1
    assert len(sweep["success"]) == len(sweep["tci"]) == 11 and sweep["success"][0] == 1.0
    assert all(0 < t <= 1 for t in sweep["tci"])
    picture = Path(sweep["picture"])
    assert picture == out.with_name("touch_posture_sweep.png") and picture.stat().st_size > 5000
    rescue, demand = result["capacity_rescue"], result["demand"]
    assert rescue["limit"] == "torque" and rescue["scale"] == 10.0 and 0 <= rescue["success"] <= 1
    assert demand["demands"] == [0.5] and demand["kinds"] == ["velocity"] and len(demand["joints"]) == 12
    for expert in ("compatible", "incompatible"):
        frac = np.array(demand[expert]["peak_torque_fraction_of_limit"])
        assert ((frac >= 0) & (frac <= 1 + 1e-9)).all() and frac[:6].max() > 0  # the left arm moved
        np.testing.assert_allclose(
            np.array(demand[expert]["peak_torque_mean"]) / demand["torque_limits"], frac
        )
    printed = capsys.readouterr().out
    assert "capacity rescue (torque limit x10)" in printed and "random_walk" in printed
    with pytest.raises(InvalidInputError, match="sweep_postures"):
        validate_task(
            ValidationConfig(touch_ball_task, mechanism=True, sweep_postures=(1.5,)), progress=False
        )
    bad = {"postures": [0.0, 1.0], "success": [1.0], "tci": [0.5, 0.4]}
    with pytest.raises(InvalidInputError, match="equal length"):
        plot_posture_sweep(bad, tmp_path / "bad.png")


@pytest.mark.slow
def test_validation_is_the_same_with_worker_processes(touch_ball_task):
    cfg = dict(task=touch_ball_task, episodes=2, replays=1)
    one = validate_task(ValidationConfig(**cfg), progress=False)
    two = validate_task(ValidationConfig(**cfg, workers=2), progress=False)
    assert one == two

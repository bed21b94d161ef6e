import json

import h5py
import numpy as np
import pytest

from manidp.cli import main
from manidp.errors import InvalidInputError
from manidp.sim.demos import DemoConfig, existing_episodes, generate_demos
from manidp.sim.validate import (
    CRITERIA,
    SEED_BLOCK,
    RandomWalk,
    ValidationConfig,
    _mean_actions,
    _spread,
    validate_task,
    validity_table,
)
from manidp.viz.sweep import plot_posture_sweep, plot_validity_grid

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
    cfg = ValidationConfig(
        task=touch_ball_task,
        episodes=3,
        replays=2,
        other_seeds=2,
        mixed=4,
        mean_episodes=3,
        grid_seeds=1,
        grid_postures=(0.0, 1.0),
        grid_levels=(0.0, 1.0),
    )
    result = validate_task(cfg, progress=False)
    for key in ("compatible", "incompatible", "idle", "random_walk"):
        assert 0.0 <= result[key] <= 1.0 and key in result["tci"]
    assert result["idle"] == 0.0 and result["compatible"] == 1.0
    assert "capacity_rescue" not in result  # the mechanism checks run only when asked for
    # open-loop replay from the same seed reproduces the outcome
    assert result["determinism"] == {"replays": 2, "recorded_success": 1.0, "agreement": 1.0}
    assert result["replay_other_seeds"]["episodes"] == 4 and result["replay_mean"]["episodes"] == 3
    assert result["mixed"]["episodes"] == 4 and 0 <= result["mixed"]["kept"] <= 4
    assert np.asarray(result["grid"]["success"]).shape == (2, 2)
    assert result["posture_sweep"]["seeds"] == 2
    assert result["spread"]["compatible"]["demonstrations"] == 2
    assert set(result["criteria"]) <= {c[0] for c in CRITERIA}
    assert result["valid"] == all(c["holds"] for c in result["criteria"].values())


def test_mean_actions_pads_each_demonstration_with_its_last_action():
    demos = [{"actions": [[0.0] * 14, [2.0] * 14], "steps": 2}, {"actions": [[4.0] * 14], "steps": 1}]
    np.testing.assert_allclose(_mean_actions(demos), [[2.0] * 14, [3.0] * 14])
    spread = _spread(demos)
    assert spread["length_min"] == 1 and spread["length_max"] == 2
    assert spread["joint_target_std_rad"] == pytest.approx(2.0)  # std of (0, 4) over the first step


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


def test_validate_task_command_writes_the_mechanism_checks_and_the_pictures(
    tmp_path, capsys, touch_ball_task
):
    table_dir = tmp_path / "validation"
    out = table_dir / "touch_ball.json"
    small = [
        "--episodes",
        "1",
        "--replays",
        "1",
        "--other-seeds",
        "1",
        "--mean-episodes",
        "1",
        "--mixed",
        "2",
        "--grid-seeds",
        "1",
    ]
    assert main(["validate-task", touch_ball_task, *small, "--mechanism", "--out-dir", str(table_dir)]) == 0
    result = json.loads(out.read_text())
    sweep, grid = result["posture_sweep"], result["grid"]
    assert sweep["postures"] == grid["postures"] == [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]
    assert sweep["seeds"] == 5 and np.asarray(grid["success"]).shape == (6, 5)
    # the sweep is the grid's mean over the demand levels
    np.testing.assert_allclose(sweep["success"], np.mean(grid["success"], axis=1))
    assert grid["difficulty"][0] == 0.1 and grid["difficulty"][-1] == 0.2
    assert all(0 < t <= 1 for t in sweep["tci"])
    for key, name in (("posture_sweep", "touch_ball_posture_sweep.png"), ("grid", "touch_ball_grid.png")):
        assert result[key]["picture"] == name  # beside the report, named relative to it
        assert out.with_name(name).stat().st_size > 5000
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
    assert "replay on other seeds" in printed and "success grid" in printed
    table = (table_dir / "validity.md").read_text()
    assert table.count("\n") == 3 and "| touch_ball |" in table
    assert main(["validate-task", "nope", "--out-dir", str(table_dir)]) != 0
    assert "unknown task(s) ['nope']" in capsys.readouterr().err
    with pytest.raises(InvalidInputError, match="grid_postures"):
        validate_task(ValidationConfig(touch_ball_task, grid_postures=(1.5,)), progress=False)
    bad = {"postures": [0.0, 1.0], "success": [1.0], "tci": [0.5, 0.4]}
    with pytest.raises(InvalidInputError, match="equal length"):
        plot_posture_sweep(bad, tmp_path / "bad.png")
    with pytest.raises(InvalidInputError, match="shape"):
        plot_validity_grid(
            {"postures": [0, 1], "difficulty": [1, 2, 3], "success": [[1, 0]]}, tmp_path / "g.png"
        )


@pytest.mark.slow
def test_validation_is_the_same_with_worker_processes(touch_ball_task):
    cfg = dict(
        task=touch_ball_task, episodes=2, replays=1, other_seeds=1, mixed=2, grid_seeds=1, grid_levels=(1.0,)
    )
    one = validate_task(ValidationConfig(**cfg), progress=False)
    two = validate_task(ValidationConfig(**cfg, workers=2), progress=False)
    assert one == two


def test_seed_offset_moves_every_seed_and_the_table_gives_intervals(touch_ball_task):
    cfg = dict(
        task=touch_ball_task, episodes=2, replays=1, other_seeds=1, mixed=2, mean_episodes=1, grid_seeds=1
    )
    cfg.update(grid_postures=(0.0,), grid_levels=(1.0,))
    base = validate_task(ValidationConfig(**cfg), progress=False)
    moved = validate_task(ValidationConfig(**cfg, seed_offset=SEED_BLOCK), progress=False)
    assert base["seed_offset"] == 0 and moved["seed_offset"] == SEED_BLOCK
    for name, (first, last) in base["seeds"].items():  # every seed set moved by the block, none shared
        assert moved["seeds"][name] == [first + SEED_BLOCK, last + SEED_BLOCK], name
    compatible = moved["criteria"]["compatible"]
    assert (
        compatible["trials"] == 2
        and compatible["interval"][0] <= compatible["value"] <= compatible["interval"][1]
    )
    low, high = compatible["interval"]
    assert 0.0 <= low < high <= 1.0  # two trials: a wide interval, never a point
    table = validity_table([moved])
    assert f"(seeds +{SEED_BLOCK})" in table and f"({low:.2f}-{high:.2f})" in table
    for bad in (-SEED_BLOCK, 5, 1.5):
        with pytest.raises(InvalidInputError, match="seed_offset"):
            validate_task(ValidationConfig(**cfg, seed_offset=bad), progress=False)

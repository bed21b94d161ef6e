import h5py
import numpy as np

from manidp.cli import main
from manidp.sim.demos import DemoConfig, existing_episodes, generate_demos
from manidp.sim.validate import ValidationConfig, validate_task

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
    for key in ("compatible", "incompatible", "idle", "replay"):
        assert 0.0 <= result[key] <= 1.0 and key in result["tci"]
    assert result["idle"] == 0.0 and result["compatible"] == 1.0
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

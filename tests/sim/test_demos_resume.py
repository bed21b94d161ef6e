"""`manidp demos` resume (issue 10): numbering after a gap, seeds after the highest, summary from
the files, leftovers of a killed writer, folders recorded with other settings, and a kill in the
middle of an episode's write. The bookkeeping is tested with a fast stand-in for the simulated
expert (`fake_worker`: seed-determined episodes, every third seed fails); the slow test runs the
small TouchBall task of tests/sim in worker processes."""

import json
import os
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from manidp.errors import ResumeError
from manidp.sim import demos, rollout
from manidp.sim.demos import DemoConfig, existing_episodes, generate_demos, posture_for_seed
from manidp.sim.rollout import EpisodeRecord


def fake_worker(args):
    """Episodes of 5 steps determined by their seed; seeds 2, 5, 8, ... fail."""
    task, seeds, _cameras, posture, _length = args
    records = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        q = rng.normal(size=(5, 14))
        rec = EpisodeRecord(
            task,
            seed,
            q,
            q,
            q,
            np.zeros((5, 3)),
            np.tile(np.eye(3), (5, 1, 1)),
            np.ones(5),
            seed % 3 != 2,
            0.5,
        )
        rec.attrs["posture"] = posture_for_seed(seed, posture)
        records.append(rec)
    return records


@pytest.fixture
def fake(monkeypatch, touch_ball_task):
    monkeypatch.setattr(demos, "_worker", fake_worker)
    return touch_ball_task


def _seeds(folder):
    return {p.name: s for p, s in existing_episodes(folder)}


def _contents(folder):
    """name -> (seed, qpos bytes) of every episode file."""
    out = {}
    for p, s in existing_episodes(folder):
        with h5py.File(p) as f:
            out[p.name] = (s, f["/observations/qpos"][()].tobytes())
    return out


def test_a_gap_in_the_numbering_is_never_refilled_over_a_real_episode(tmp_path, fake):
    generate_demos(DemoConfig(task=fake, n=3, out=tmp_path))
    first = _seeds(tmp_path)
    (tmp_path / "episode_0001.hdf5").unlink()  # the user deleted one
    summary = generate_demos(DemoConfig(task=fake, n=3, out=tmp_path))
    now = _seeds(tmp_path)
    assert sorted(now) == ["episode_0000.hdf5", "episode_0002.hdf5", "episode_0003.hdf5"]
    assert now["episode_0002.hdf5"] == first["episode_0002.hdf5"]  # the real episode kept
    assert now["episode_0003.hdf5"] > max(first.values())  # the next seed after the highest used
    assert len(set(now.values())) == 3
    assert summary["episodes"] == 3
    assert json.loads((tmp_path / "summary.json").read_text())["episodes"] == 3


def test_leftover_temporaries_are_removed_and_not_counted(tmp_path, fake):
    generate_demos(DemoConfig(task=fake, n=1, out=tmp_path))
    (tmp_path / ".episode_0001.k2j3.tmp.hdf5").write_bytes(b"\x89HDF torn")
    (tmp_path / ".episode_0002.x7q1.tmp.hdf5").write_bytes((tmp_path / "episode_0000.hdf5").read_bytes())
    summary = generate_demos(DemoConfig(task=fake, n=1, out=tmp_path))
    assert summary["episodes"] == 1 and summary["tried_this_run"] == 0
    assert not list(tmp_path.glob(".*"))


def test_a_folder_recorded_with_other_settings_is_refused(tmp_path, fake):
    generate_demos(DemoConfig(task=fake, n=1, out=tmp_path))
    before = sorted(p.name for p in tmp_path.iterdir())
    for change, text in (
        ({"task": "box_lifting"}, "task 'touch_ball' there, 'box_lifting' now"),
        ({"posture": "compatible"}, "posture 'mixed' there, 'compatible' now"),
        ({"cameras": ("top",)}, "cameras [] there, ['top'] now"),
        ({"length": "episode"}, "length 'done' there, 'episode' now"),
    ):
        with pytest.raises(ResumeError, match="other settings") as err:
            generate_demos(DemoConfig(**{"task": fake, "n": 2, "out": tmp_path, **change}))
        assert text in str(err.value)
    (tmp_path / "summary.json").unlink()  # without a summary the episodes' own task attribute decides
    with pytest.raises(ResumeError, match="episodes of task 'touch_ball'"):
        generate_demos(DemoConfig(task="box_lifting", n=2, out=tmp_path))
    assert sorted(p.name for p in tmp_path.iterdir()) == [n for n in before if n != "summary.json"]


def test_a_folder_recorded_before_length_existed_holds_done_recordings(tmp_path, fake):
    generate_demos(DemoConfig(task=fake, n=1, out=tmp_path))
    summary = json.loads((tmp_path / "summary.json").read_text())
    del summary["length"]  # as written before `length` existed
    (tmp_path / "summary.json").write_text(json.dumps(summary))
    with pytest.raises(ResumeError, match="length 'done' there, 'episode' now"):
        generate_demos(DemoConfig(task=fake, n=2, out=tmp_path, length="episode"))
    assert generate_demos(DemoConfig(task=fake, n=2, out=tmp_path))["episodes"] == 2


def test_killed_mid_episode_write_resumes_to_the_uninterrupted_result(tmp_path, fake, monkeypatch):
    straight = tmp_path / "straight"
    generate_demos(DemoConfig(task=fake, n=3, out=straight))
    resumed = tmp_path / "resumed"
    original = rollout.write_episode
    calls = []

    def torn_write(path, qpos, **kw):
        calls.append(path)
        if len(calls) == 2:  # the second episode: half written into its temporary, then killed

            def half(tmp):
                with h5py.File(tmp, "w") as f:
                    f.create_dataset("/observations/qpos", data=qpos)
                raise KeyboardInterrupt

            from manidp.utils.io import atomic_path

            with atomic_path(path) as tmp:
                half(tmp)
        return original(path, qpos, **kw)

    monkeypatch.setattr(rollout, "write_episode", torn_write)
    with monkeypatch.context() as m:
        # what a SIGKILL leaves: atomic_path's clean-up does not run, so the temporary stays
        m.setattr("manidp.utils.io.Path.unlink", lambda self, missing_ok=False: None)
        with pytest.raises(KeyboardInterrupt):
            generate_demos(DemoConfig(task=fake, n=3, out=resumed))
    monkeypatch.setattr(rollout, "write_episode", original)
    assert [p.name for p, _ in existing_episodes(resumed)] == ["episode_0000.hdf5"]
    assert len(list(resumed.glob(".episode_0001.*.tmp.hdf5"))) == 1  # the torn temporary
    summary = generate_demos(DemoConfig(task=fake, n=3, out=resumed))
    assert _contents(resumed) == _contents(straight)  # nothing lost, nothing duplicated
    assert summary["episodes"] == 3 and not list(resumed.glob(".*"))


SCRIPT = """
import sys, time
sys.path.insert(0, {tests!r})
from tests.sim.conftest import TouchBall
from manidp.sim.tasks import TASKS
TASKS["touch_ball"] = TouchBall
from manidp.sim import demos
slow = demos._worker
def worker(args):
    time.sleep(0.5)
    return slow(args)
demos._worker = worker
demos.generate_demos(demos.DemoConfig(task="touch_ball", n=40, out={out!r}, workers=2))
"""


def _children(pid):
    out = subprocess.run(["ps", "-o", "pid=", "--ppid", str(pid)], capture_output=True, text=True).stdout
    return [int(p) for p in out.split()]


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    with open(f"/proc/{pid}/stat") as f:
        return f.read().split()[2] != "Z"


@pytest.mark.slow
def test_sigkilled_parent_with_workers_leaves_no_orphans_and_resumes(tmp_path):
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    out = tmp_path / "demos"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.path.join(root, "src")}
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT.format(tests=root, out=str(out))], env=env)
    deadline = time.time() + 120
    while time.time() < deadline and len(list(out.glob("episode_*.hdf5"))) < 2:
        time.sleep(0.2)
    workers = _children(proc.pid)
    assert len(workers) >= 2, workers
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    time.sleep(3)
    assert [w for w in workers if _alive(w)] == []
    have = _seeds(out)
    assert len(have) >= 2 and len(set(have.values())) == len(have)

"""`manidp eval` resume (issue 10): a kill in the middle of a JSONL line, policies that share a name
but not their files, and worker processes that die with their parent. TouchBall task of tests/sim."""

import os
import signal
import subprocess
import sys
import time
from argparse import Namespace

import pytest
import torch

from manidp.cli.evaluation import _policy_source
from manidp.errors import InvalidInputError
from manidp.eval import policy_eval
from manidp.eval.policy_eval import EvalConfig, evaluate_policy, load_records
from tests.eval.test_policy_eval import IdlePolicy, task, without_wall  # noqa: F401 (fixture)


@pytest.fixture(autouse=True, scope="module")
def one_thread():
    """One torch thread: the machine's cores are shared, and two threads per process oversubscribe them."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_killed_mid_jsonl_line_resumes_to_the_uninterrupted_result(tmp_path, task, monkeypatch):  # noqa: F811
    straight = evaluate_policy(
        IdlePolicy, EvalConfig(task=task, episodes=3, out=tmp_path / "a", plot=False), progress=False
    )
    out = tmp_path / "b"
    original, calls = os.fsync, []

    def torn_fsync(fd):
        calls.append(fd)
        if len(calls) == 2:  # the second record: only half of its line reached the disk
            size = os.fstat(fd).st_size
            line = (out / "episodes.jsonl").read_text().splitlines(keepends=True)[-1]
            os.ftruncate(fd, size - len(line) // 2)
            raise KeyboardInterrupt
        return original(fd)

    monkeypatch.setattr(policy_eval.os, "fsync", torn_fsync)
    with pytest.raises(KeyboardInterrupt):
        evaluate_policy(IdlePolicy, EvalConfig(task=task, episodes=3, out=out, plot=False), progress=False)
    monkeypatch.setattr(policy_eval.os, "fsync", original)
    text = (out / "episodes.jsonl").read_text()
    assert text.count("\n") == 1 and not text.endswith("\n")  # one record and a torn one
    made = []

    class Counting(IdlePolicy):
        resets = 0

        def reset(self):
            self.resets += 1

    def counting():
        made.append(Counting())
        return made[-1]

    resumed = evaluate_policy(
        counting, EvalConfig(task=task, episodes=3, out=out, plot=False), progress=False
    )
    assert made[0].resets == 2  # the torn episode and the third ran again, the first did not
    records = load_records(out)
    assert len(records) == 3 and len({r["seed"] for r in records}) == 3  # none lost, none twice
    assert without_wall(records) == without_wall(load_records(tmp_path / "a"))
    assert resumed == straight


def test_a_policy_of_the_same_name_from_other_files_is_refused(tmp_path, task):  # noqa: F811
    out = tmp_path / "ev"
    one = {"policy_files_sha256": "1" * 64, "profile_sha256": None, "guidance": None}
    evaluate_policy(IdlePolicy, EvalConfig(task=task, episodes=1, out=out, policy_source=one), progress=False)
    other = {**one, "profile_sha256": "2" * 64}
    with pytest.raises(InvalidInputError, match="policy_source"):
        evaluate_policy(
            IdlePolicy, EvalConfig(task=task, episodes=2, out=out, policy_source=other), progress=False
        )
    assert len(load_records(out)) == 1


def test_policy_source_tells_folders_apart_by_content(tmp_path):
    for name, weights in (("a", b"1234"), ("b", b"1234"), ("c", b"1235")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "config.json").write_text("{}")
        (tmp_path / name / "model.safetensors").write_bytes(weights)
    (tmp_path / "p.json").write_text("{}")
    src = {n: _policy_source(Namespace(policy=tmp_path / n, profile=None, guidance=None)) for n in "abc"}
    assert src["a"] == src["b"] != src["c"]  # a copied folder may resume; a retrained one may not
    guided = _policy_source(Namespace(policy=tmp_path / "a", profile=tmp_path / "p.json", guidance="on"))
    assert guided != src["a"] and guided["profile_sha256"] is not None


SCRIPT = """
import sys
sys.path[:0] = [{root!r}]
from tests.eval.test_policy_eval import make_noisy_expert, register_task
register_task()
from manidp.eval.policy_eval import EvalConfig, evaluate_policy
evaluate_policy(make_noisy_expert, EvalConfig(task="touch_ball", episodes=60, out={out!r}, workers=2))
"""


def _descendants(pid):
    out = subprocess.run(["ps", "-e", "-o", "pid=,ppid="], capture_output=True, text=True).stdout
    pairs = [tuple(int(v) for v in line.split()) for line in out.splitlines() if line.strip()]
    found, frontier = [], [pid]
    while frontier:
        parent = frontier.pop()
        kids = [p for p, pp in pairs if pp == parent]
        found += kids
        frontier += kids
    return found


def _alive(pid):
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.slow
def test_sigkilled_parent_with_workers_leaves_no_orphans_and_resumes(tmp_path):
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    out = tmp_path / "ev"
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": os.path.join(root, "src")}
    proc = subprocess.Popen([sys.executable, "-c", SCRIPT.format(root=root, out=str(out))], env=env)
    deadline = time.time() + 240
    jsonl = out / "episodes.jsonl"
    while time.time() < deadline and (not jsonl.exists() or jsonl.read_text().count("\n") < 2):
        time.sleep(0.2)
    children = _descendants(proc.pid)
    assert len(children) >= 2, children
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    time.sleep(3)
    assert [c for c in children if _alive(c)] == []
    done = load_records(out)
    assert len(done) >= 2 and len({r["seed"] for r in done}) == len(done)

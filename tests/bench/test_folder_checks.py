"""A bench folder checked against the run before any work (issue 21): damaged result files are
rewritten, a deleted demonstration or policy is refused, a refused settings change computes
nothing and leaves bench_config.json as it was, and a run of fewer methods keeps the others."""

import json
import shutil

import pytest

from manidp.bench import jobs
from manidp.bench.config import preset
from manidp.bench.pipeline import run_bench
from manidp.errors import ResumeError

from .tiny import tiny_config, without_timing

TASK = "box_lifting"


@pytest.fixture
def copy(finished, tmp_path):
    """A copy of the finished tiny run, and a list that records every job called on it."""
    out, results = finished
    dest = tmp_path / "run"
    shutil.copytree(out, dest)
    return dest, results


@pytest.fixture
def no_jobs(monkeypatch):
    calls = []
    for name in ("demos_job", "profile_job", "train_job", "gmr_job", "eval_job"):
        monkeypatch.setattr(jobs, name, lambda *a, _n=name, **k: calls.append(_n))
    return calls


def truncate(path):
    path.write_text(path.read_text()[: len(path.read_text()) // 2])


def test_a_truncated_table1_json_is_computed_again(copy, no_jobs):
    out, results = copy
    truncate(out / TASK / "table1.json")
    again = run_bench(tiny_config(), out)
    assert no_jobs == []
    assert without_timing(again) == without_timing(results)
    assert json.loads((out / TASK / "table1.json").read_text())["table1"]["demos_dir"] == f"{TASK}/demos"


def test_a_truncated_evaluation_summary_is_merged_again(copy, no_jobs):
    out, results = copy
    path = out / TASK / "eval" / "dp" / "summary.json"
    intact = path.read_text()
    truncate(path)
    again = run_bench(tiny_config(), out)
    assert no_jobs == []
    assert path.read_text() == intact
    assert without_timing(again) == without_timing(results)


def test_a_deleted_demonstration_is_refused_not_trained_around(copy, no_jobs):
    out, _ = copy
    (out / TASK / "demos" / "episode_0001.hdf5").unlink()
    for stage in ("profile", "train", "tune", "eval"):  # the stages after it, deleted too
        shutil.rmtree(out / TASK / stage)
    with pytest.raises(
        ResumeError, match=r"lists 2 demonstrations, the folder holds 1 \(missing episode_0001"
    ):
        run_bench(tiny_config(), out)
    assert no_jobs == []
    assert not (out / TASK / "profile").exists() and not (out / TASK / "train").exists()


def test_changed_demonstrations_are_refused_and_so_is_what_was_built_from_others(copy, no_jobs):
    import h5py

    out, _ = copy
    with h5py.File(out / TASK / "demos" / "episode_0000.hdf5", "r+") as f:
        f.attrs["edited"] = 1
    with pytest.raises(ResumeError, match="files changed since they were recorded"):
        run_bench(tiny_config(), out)
    record_path = out / TASK / "demos" / "stage.json"  # as if recorded anew with these files
    record = json.loads(record_path.read_text())
    record["result"] |= jobs.demos_inputs(out / TASK / "demos")
    record_path.write_text(json.dumps(record))
    with pytest.raises(ResumeError, match=r"profile was made from other demonstrations"):
        run_bench(tiny_config(), out)
    assert no_jobs == []


def test_deleted_weights_are_refused(copy, no_jobs):
    out, _ = copy
    shutil.rmtree(out / TASK / "train" / "gmr" / "policy")
    with pytest.raises(ResumeError, match=r"train/gmr/policy is missing, though its gmr stage finished"):
        run_bench(tiny_config(), out)
    assert no_jobs == []


@pytest.mark.parametrize("config", [tiny_config(trials=3), preset("full")], ids=["trials-3", "preset-full"])
def test_a_refused_settings_change_does_no_work_and_keeps_the_record(copy, no_jobs, config):
    out, _ = copy
    before = (out / "bench_config.json").read_bytes()
    listing = sorted(p.relative_to(out) for p in out.rglob("*"))
    with pytest.raises(ResumeError, match="other settings"):
        run_bench(config, out)
    assert no_jobs == []
    assert (out / "bench_config.json").read_bytes() == before
    assert sorted(p.relative_to(out) for p in out.rglob("*")) == listing  # no new chunk folder


def test_fewer_methods_keep_the_other_methods_results(copy, no_jobs):
    out, results = copy
    again = run_bench(tiny_config(methods=("gmr",)), out)
    assert no_jobs == []
    assert set(again["tasks"][TASK]["methods"]) == {"act", "dp", "gmr", "manidp"}
    assert without_timing(again) == without_timing(results)
    assert json.loads((out / "results.json").read_text()) == again
    assert json.loads((out / "bench_config.json").read_text())["methods"] == ["act", "dp", "gmr", "manidp"]

"""`manidp bench` end to end on a tiny configuration: one task, 2 demonstrations, 2 training steps of
small networks, 2 test trials; skip, resume after a crash, and reproducibility."""

import json
import shutil

import pytest
import torch

from manidp.bench import jobs, pipeline
from manidp.bench.config import BenchConfig, TrainSettings
from manidp.bench.pipeline import run_bench
from manidp.bench.results import format_table
from manidp.errors import ResumeError

TIMING = ("train_seconds", "eval_seconds")


def tiny_config(**changes) -> BenchConfig:
    small = {"steps": 2, "batch_size": 4, "warmup_steps": 0, "checkpoint_every": 2}
    cfg = BenchConfig(
        preset="custom",
        tasks=("box_lifting",),
        methods=("act", "dp", "gmr", "manidp"),
        n_demos=2,
        demo_posture="compatible",
        trials=2,
        val_trials=1,
        scales=(0.0, 0.5),
        profile_components=2,
        gmr_components=2,
        dp=TrainSettings(**small, policy_overrides={"down_dims": [8, 16]}),
        act=TrainSettings(**small, policy_overrides={"dim_model": 16, "n_heads": 2, "dim_feedforward": 32}),
        eval_chunk=2,
        videos=0,
        workers=1,
        threads=1,
        plots=False,
    )
    return cfg.with_changes(**changes)


def without_timing(results):
    """results.json's content less the recorded wall times (which no two runs share)."""
    out = json.loads(json.dumps(results))
    for entry in out["tasks"].values():
        for r in entry["methods"].values():
            for key in TIMING:
                r.pop(key)
    return out


@pytest.fixture(scope="module")
def finished(tmp_path_factory):
    threads = torch.get_num_threads()
    out = tmp_path_factory.mktemp("bench") / "run"
    results = run_bench(tiny_config(), out)
    torch.set_num_threads(threads)
    return out, results


def test_end_to_end_schema(finished):
    out, results = finished
    on_disk = json.loads((out / "results.json").read_text())
    assert on_disk == results
    task = results["tasks"]["box_lifting"]
    assert task["kind"] == "bam"
    assert set(task["methods"]) == {"act", "dp", "gmr", "manidp"}
    for r in task["methods"].values():
        assert r["trials"] == 2 and 0 <= r["successes"] <= 2
        assert r["msr"] == r["successes"] / 2
        assert r["ci95"][0] <= r["msr"] <= r["ci95"][1]
        assert r["seeds"] == [30000, 30001]
        assert sum(r["success_per_seed"]) == r["successes"]
        assert (out / r["policy_dir"] / "config.json").exists()
        assert (out / r["eval_dir"] / "summary.json").exists()
        lines = (out / r["eval_dir"] / "episodes.jsonl").read_text().splitlines()
        assert [json.loads(line)["seed"] for line in lines] == [30000, 30001]
    tuning = task["tuning"]
    assert tuning["scales"] == [0.0, 0.5] and tuning["val_trials"] == 1
    assert tuning["chosen"] in tuning["scales"]
    best = max(tuning["val_successes"])
    assert tuning["chosen"] == min(
        s for s, k in zip(tuning["scales"], tuning["val_successes"], strict=True) if k == best
    )
    # the tuning episodes ran on the validation seeds, never on the test seeds
    val = (out / "box_lifting/tune/scale_0.5/episodes.jsonl").read_text().splitlines()
    assert [json.loads(line)["seed"] for line in val] == [40000]
    # DP and ManiDP share one network
    assert task["methods"]["dp"]["policy_dir"] == task["methods"]["manidp"]["policy_dir"]
    paired = task["paired"]["dp_vs_manidp"]
    dp, mani = task["methods"]["dp"]["success_per_seed"], task["methods"]["manidp"]["success_per_seed"]
    assert paired["n10"] == sum(a and not b for a, b in zip(dp, mani, strict=True))
    assert paired["n01"] == sum(b and not a for a, b in zip(dp, mani, strict=True))
    overall = results["overall"]["dp"]
    assert overall["trials"] == 2 and overall["successes"] == task["methods"]["dp"]["successes"]
    csv_rows = (out / "results.csv").read_text().splitlines()
    assert len(csv_rows) == 1 + 4 + 4  # header, task rows, overall rows
    table = format_table(results)
    assert "box_lifting" in table and "overall" in table and "McNemar" in table


def test_rerun_skips_every_finished_stage(finished, monkeypatch):
    out, results = finished
    calls = []
    for name in ("demos_job", "profile_job", "train_job", "gmr_job", "eval_job"):
        monkeypatch.setattr(jobs, name, lambda *a, _n=name, **k: calls.append(_n))
    again = run_bench(tiny_config(), out)
    assert calls == []
    assert again == results


def test_other_settings_are_refused(finished, tmp_path):
    out, _ = finished
    shutil.copytree(out / "box_lifting" / "demos", tmp_path / "box_lifting" / "demos")
    with pytest.raises(ResumeError, match="n: 2 there, 3 now"):
        run_bench(tiny_config(n_demos=3), tmp_path)


def test_killed_run_resumes_to_identical_results(finished, tmp_path, monkeypatch):
    out, results = finished
    for part in ("demos", "profile", "train"):  # the same inputs (training is tested on its own)
        shutil.copytree(out / "box_lifting" / part, tmp_path / "box_lifting" / part)
    real = jobs.eval_job
    calls = []

    def dies_on_third(*args, **kwargs):
        calls.append(kwargs["settings"]["seed_base"])
        if len(calls) == 3:
            raise KeyboardInterrupt("killed")
        return real(*args, **kwargs)

    monkeypatch.setattr(jobs, "eval_job", dies_on_third)
    with pytest.raises(KeyboardInterrupt):
        run_bench(tiny_config(), tmp_path)
    assert not (tmp_path / "results.json").exists()
    finished_before = len(calls) - 1
    calls.clear()
    monkeypatch.setattr(jobs, "eval_job", lambda *a, **k: (calls.append(1), real(*a, **k))[1])
    again = run_bench(tiny_config(), tmp_path)
    total_chunks = 2 + 4  # validation (2 scales x 1 episode) and test (4 methods x 2 episodes) chunks
    assert len(calls) == total_chunks - finished_before
    assert without_timing(again) == without_timing(results)


def test_same_checkpoints_and_seeds_give_identical_results(finished, tmp_path):
    out, results = finished
    for part in ("demos", "profile", "train"):
        shutil.copytree(out / "box_lifting" / part, tmp_path / "box_lifting" / part)
    again = run_bench(tiny_config(methods=("dp", "manidp")), tmp_path)
    for m in ("dp", "manidp"):
        a, b = (
            dict(again["tasks"]["box_lifting"]["methods"][m]),
            dict(results["tasks"]["box_lifting"]["methods"][m]),
        )
        for key in TIMING:
            a.pop(key), b.pop(key)
        assert a == b
    assert again["tasks"]["box_lifting"]["tuning"] == results["tasks"]["box_lifting"]["tuning"]


def test_choose_scale_breaks_ties_towards_the_smallest():
    assert pipeline.choose_scale([0.0, 0.5, 1.0], [3, 5, 5]) == 0.5
    assert pipeline.choose_scale([1.0, 0.0, 0.5], [4, 4, 2]) == 0.0

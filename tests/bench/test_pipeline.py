"""`manidp bench` end to end on a tiny configuration: one task, 2 demonstrations, 2 training steps of
small networks, 2 test trials; skip, resume after a crash, and reproducibility."""

import json
import shutil

import pytest

from manidp.bench import jobs, pipeline
from manidp.bench.pipeline import run_bench
from manidp.bench.results import format_table
from manidp.errors import ResumeError

from .tiny import tiny_config, without_timing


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
        summary = json.loads((out / r["eval_dir"] / "summary.json").read_text())
        assert r["capacity_margin_min_mean"] == summary["capacity_margin_min_mean"]  # the uncapped column
        assert r["tci_normalized_mean"] == summary["tci_normalized_mean"]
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
    """Killed during the evaluations, then rerun: the finished chunks are not redone, and the
    results equal the first run's (the same checkpoints and seeds give the same results.json, its
    recorded wall times aside)."""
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


def test_choose_scale_breaks_ties_towards_the_smallest():
    assert pipeline.choose_scale([0.0, 0.5, 1.0], [3, 5, 5]) == 0.5
    assert pipeline.choose_scale([1.0, 0.0, 0.5], [4, 4, 2]) == 0.0


def test_sweep_reuses_the_validation_episodes(finished, monkeypatch):
    from manidp.bench.sweep import run_sweep

    out, results = finished
    calls = []
    monkeypatch.setattr(jobs, "eval_job", lambda *a, **k: calls.append(1))
    data = run_sweep(tiny_config(plots=True), out, [0.0, 0.5])
    assert calls == []  # the tuning stage's episodes at these scales are reused
    row, tuning = data["tasks"]["box_lifting"], results["tasks"]["box_lifting"]["tuning"]
    assert row["scales"] == tuning["scales"] and row["successes"] == tuning["val_successes"]
    assert row["tci"] == tuning["val_tci"]
    for name in ("sweep.json", "sweep.csv", "sweep.png"):
        assert (out / "sweep" / name).stat().st_size > 0
    assert len((out / "sweep" / "sweep.csv").read_text().splitlines()) == 1 + 2


def test_act_trains_at_the_bench_learning_rate(finished):
    """ACT's config carries its own optimiser rate (1e-5); the bench's `act.lr` must replace it, or
    ACT trains 30x slower than the preset says (the full run's first ACT networks did)."""
    out, results = finished
    policy_dir = out / results["tasks"]["box_lifting"]["methods"]["act"]["policy_dir"]
    config = json.loads((policy_dir / "config.json").read_text())
    assert config["type"] == "manidp.act"
    assert config["config"]["optimizer_lr"] == tiny_config().act.lr

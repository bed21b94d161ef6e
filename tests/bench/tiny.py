"""The tiny bench configuration of the tests and helpers to compare results."""

import json

from manidp.bench.config import BenchConfig, TrainSettings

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
        for method in (entry.get("table1") or {}).get("methods", {}).values():
            for score in method.values():
                if isinstance(score, dict):
                    score.pop("fit_regress_seconds", None)
    return out

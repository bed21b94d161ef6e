"""ManiDP's validation grid in `manidp bench`: further guidance settings (variant, step window,
objective) beside the paper's scales, chosen on validation seeds with the rest of the grid."""

import json
import shutil

import pytest

from manidp.bench import pipeline
from manidp.bench.config import BenchConfig, GuidanceSetting, preset
from manidp.bench.pipeline import PAPER, run_bench
from manidp.bench.results import format_table
from manidp.errors import InvalidInputError
from manidp.learning.spd_gmm import SPDGMM

from .tiny import tiny_config

TORQUE = GuidanceSetting("torque_late", variant="tweedie", window=1, objective="torque_bme", scales=(0.1,))


def test_choose_cell_prefers_dp_then_the_paper_then_the_grid_order():
    cells = [(PAPER, 0.0), (PAPER, 0.5), (PAPER, 1.0), ("a", 0.1), ("a", 0.03), ("b", 0.01)]
    assert pipeline.choose_cell(cells, [2, 2, 2, 2, 2, 2]) == (PAPER, 0.0)
    assert pipeline.choose_cell(cells, [1, 1, 3, 3, 1, 3]) == (PAPER, 1.0)
    assert pipeline.choose_cell(cells, [1, 1, 1, 3, 3, 3]) == ("a", 0.03)
    assert pipeline.choose_cell(cells, [1, 1, 1, 1, 1, 4]) == ("b", 0.01)


def test_the_grid_round_trips_and_bad_entries_are_refused():
    cfg = preset("full")
    cfg.check()
    again = BenchConfig.from_dict(json.loads(json.dumps(cfg.to_dict())))
    assert again == cfg and again.guidance_grid[1].objective == "torque_bme"
    bad = [
        {"name": "paper"},
        {"name": "x y"},
        {"name": "w", "variant": "nope"},
        {"name": "w", "window": 0},
        {"name": "w", "objective": "speed"},
        {"name": "w", "scales": (0.0,)},
        {"name": "w", "scales": (0.1, 0.1)},
    ]
    for entry in bad:
        with pytest.raises(InvalidInputError, match="guidance_grid entry"):
            tiny_config(guidance_grid=(GuidanceSetting(**entry),)).check()
    with pytest.raises(InvalidInputError, match="distinct"):
        tiny_config(guidance_grid=(TORQUE, TORQUE)).check()


def test_a_grid_setting_is_tuned_on_validation_seeds_with_its_own_profile(finished, tmp_path):
    out, _ = finished
    for part in ("demos", "profile", "train"):  # the same inputs as the shared tiny run
        shutil.copytree(out / "box_lifting" / part, tmp_path / "box_lifting" / part)
    cfg = tiny_config(methods=("dp", "manidp"), guidance_grid=(TORQUE,))
    results = run_bench(cfg, tmp_path)
    task = tmp_path / "box_lifting"
    profile = SPDGMM.load(task / "profile_torque_bme" / "profile.json")
    assert profile.metadata["objective"] == "torque_bme"
    val = (task / "tune" / "torque_late" / "scale_0.1" / "episodes.jsonl").read_text().splitlines()
    assert [json.loads(line)["seed"] for line in val] == [40000]  # validation seeds only
    tuning = results["tasks"]["box_lifting"]["tuning"]
    cells = [(c["setting"], c["scale"]) for c in tuning["grid"]]
    assert cells == [(PAPER, 0.0), (PAPER, 0.5), ("torque_late", 0.1)]
    assert tuning["grid"][2]["objective"] == "torque_bme" and tuning["grid"][2]["window"] == 1
    chosen = pipeline.choose_cell(cells, [c["successes"] for c in tuning["grid"]])
    assert (tuning["chosen_setting"], tuning["chosen"]) == chosen
    mani = results["tasks"]["box_lifting"]["methods"]["manidp"]
    assert (mani["guidance_setting"], mani["scale"]) == chosen
    assert "torque_late lambda 0.1: " in format_table(results)
    # a rerun skips everything; the paper-only records of the shared run were not redone
    assert run_bench(cfg, tmp_path)["tasks"] == results["tasks"]

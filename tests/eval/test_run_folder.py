"""An evaluation folder holds the records of one configuration: a rerun is compared with the stored
`eval_config.json` as a whole, both ways (a setting present only in the folder counts too)."""

import json

import pytest

from manidp.errors import InvalidInputError
from manidp.eval.policy_eval import EvalConfig, evaluate_policy, load_records
from manidp.policies.safety import SafetyLimits
from tests.eval.test_policy_eval import IdlePolicy, task  # noqa: F401 (fixture)


def test_a_folder_evaluated_with_safety_refuses_a_run_without(tmp_path, task):  # noqa: F811
    """eval --safety aloha --out E, then the same without --safety: refused, and the folder's
    records and summary stay as they were (it was accepted, mixing limited and unlimited episodes
    in one episodes.jsonl, then failed with KeyError 'safety_clipped_steps')."""
    out = tmp_path / "E"
    limits = SafetyLimits.for_robot("aloha").to_dict()
    evaluate_policy(IdlePolicy, EvalConfig(task=task, episodes=1, out=out, safety=limits, plot=False), False)
    before = {name: (out / name).read_text() for name in ("episodes.jsonl", "summary.json")}
    with pytest.raises(
        InvalidInputError, match=r"another configuration \(safety: \{'lower'.* there, None now"
    ):
        evaluate_policy(IdlePolicy, EvalConfig(task=task, episodes=2, out=out, plot=False), progress=False)
    assert {name: (out / name).read_text() for name in before} == before
    assert len(load_records(out)) == 1


def test_a_setting_stored_only_in_the_folder_is_compared(tmp_path, task):  # noqa: F811
    out = tmp_path / "P"
    cfg = EvalConfig(task=task, episodes=1, out=out, push_effort=0.5, plot=False)
    evaluate_policy(IdlePolicy, cfg, progress=False)
    with pytest.raises(InvalidInputError, match=r"push_effort: 0\.5 there, None now"):
        evaluate_policy(IdlePolicy, EvalConfig(task=task, episodes=1, out=out, plot=False), progress=False)
    stored = json.loads((out / "eval_config.json").read_text())
    stored.pop("push_effort")
    stored["image_size"] = None  # a key written as null matches one this version omits (None)
    (out / "eval_config.json").write_text(json.dumps(stored))
    evaluate_policy(IdlePolicy, EvalConfig(task=task, episodes=1, out=out, plot=False), progress=False)


def test_config_differences_cover_the_keys_of_both_sides():
    from manidp.eval.run_folder import config_differences

    stored = {"task": "t", "safety": {"max_step": 0.17}, "image_size": None}
    assert config_differences(stored, {"task": "t"}) == ["safety"]
    assert config_differences({"task": "t"}, stored) == ["safety"]
    assert config_differences({"task": "t", "image_size": None}, {"task": "t"}) == []


def test_summarize_refuses_records_of_two_configurations():
    from manidp.eval.summary import summarize

    plain = {"seed": 0, "success": True, "tci": 0.5, "bme_distance": None, "difficulty": 0.0, "steps": 3}
    limited = {**plain, "seed": 1, "safety_clipped_steps": 0, "safety_step_limited_steps": 1}
    limited["safety_largest_change"] = 0.1
    with pytest.raises(InvalidInputError, match="1 of 2 episode records were run with safety limits"):
        summarize([plain, limited], "t", "p", [0, 1])
    assert summarize([limited], "t", "p", [1])["safety_step_limited_steps"] == 1

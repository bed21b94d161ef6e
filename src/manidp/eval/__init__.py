"""Evaluation: metrics over demonstrations and rollouts, tables and reports."""

from manidp.eval.policy_eval import EvalConfig, evaluate_policy
from manidp.eval.profile_metrics import ReproductionScore, score_reproduction
from manidp.eval.profile_report import ProfileBenchmarkConfig, run_profile_benchmark

__all__ = [
    "EvalConfig",
    "ProfileBenchmarkConfig",
    "ReproductionScore",
    "evaluate_policy",
    "run_profile_benchmark",
    "score_reproduction",
]

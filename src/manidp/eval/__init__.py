"""Evaluation: metrics over demonstrations and rollouts, tables and reports."""

from manidp.eval.profile_metrics import ReproductionScore, score_reproduction
from manidp.eval.profile_report import ProfileBenchmarkConfig, run_profile_benchmark

__all__ = ["ProfileBenchmarkConfig", "ReproductionScore", "run_profile_benchmark", "score_reproduction"]

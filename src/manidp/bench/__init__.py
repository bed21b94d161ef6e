"""`manidp bench`: the paper's Tables I and II in simulation in one resumable command.

Stages (`manidp.bench.pipeline`): demonstrations -> expert profile -> training (DP, shared with
ManiDP; ACT; GMM-GMR) -> lambda on validation seeds -> every method on the same test seeds ->
results (`manidp.bench.results`). Jobs run in a local process pool or as Ray tasks
(`manidp.bench.executor`). Nothing below the CLI imports this package.
"""

from manidp.bench.config import BenchConfig, TrainSettings, preset
from manidp.bench.pipeline import run_bench

__all__ = ["BenchConfig", "TrainSettings", "preset", "run_bench"]

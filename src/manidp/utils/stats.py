"""Success-rate statistics: Wilson score intervals and the exact McNemar test of two policies
evaluated on the same seeds (paired outcomes)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass
from math import comb, sqrt
from statistics import NormalDist

from manidp.errors import InvalidInputError


@dataclass(frozen=True)
class RateInterval:
    """`successes` of `trials`, the rate and its two-sided Wilson score interval."""

    successes: int
    trials: int
    rate: float
    low: float
    high: float
    confidence: float

    def to_dict(self) -> dict:
        return asdict(self)

    def __str__(self) -> str:
        return f"{self.successes}/{self.trials} ({self.rate:.2f}, {self.low:.2f}-{self.high:.2f})"


def wilson_interval(successes: int, trials: int, confidence: float = 0.95) -> RateInterval:
    """Wilson score interval of a binomial rate (Wilson 1927); well-behaved at 0 and at `trials`."""
    if trials < 1 or not 0 <= successes <= trials:
        raise InvalidInputError(f"need 0 <= successes <= trials and trials >= 1, got {successes}/{trials}")
    if not 0.0 < confidence < 1.0:
        raise InvalidInputError(f"confidence must lie in (0, 1), got {confidence}")
    z = NormalDist().inv_cdf(0.5 + confidence / 2)
    p = successes / trials
    denom = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denom
    half = z * sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denom
    # at 0 or all successes the interval's outer end is the rate itself (rounding aside)
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return RateInterval(successes, trials, p, low, high, confidence)


@dataclass(frozen=True)
class PairedTest:
    """Exact McNemar test on paired outcomes: `only_a` episodes where A succeeded and B failed,
    `only_b` the reverse; `p_value` two-sided (binomial with p = 1/2 on the discordant pairs)."""

    pairs: int
    only_a: int
    only_b: int
    p_value: float
    significant: bool
    alpha: float

    def to_dict(self) -> dict:
        return asdict(self)


def mcnemar_exact(a: Sequence[bool], b: Sequence[bool], alpha: float = 0.05) -> PairedTest:
    """Compare two policies' successes on the same seeds (a[i], b[i] from seed i)."""
    if len(a) != len(b):
        raise InvalidInputError(f"paired outcomes need equal lengths, got {len(a)} and {len(b)}")
    only_a = sum(1 for x, y in zip(a, b, strict=True) if x and not y)
    only_b = sum(1 for x, y in zip(a, b, strict=True) if y and not x)
    n = only_a + only_b
    if n == 0:
        p = 1.0
    else:
        k = min(only_a, only_b)
        p = min(1.0, 2.0 * sum(comb(n, i) for i in range(k + 1)) / 2.0**n)
    return PairedTest(len(a), only_a, only_b, p, p < alpha, alpha)

import pytest
from scipy import stats as sps

from manidp.errors import InvalidInputError
from manidp.utils.stats import mcnemar_exact, wilson_interval


@pytest.mark.parametrize(("k", "n"), [(0, 10), (8, 10), (41, 50), (50, 50), (1, 1), (27, 100)])
@pytest.mark.parametrize("confidence", [0.9, 0.95])
def test_wilson_matches_scipy(k, n, confidence):
    ours = wilson_interval(k, n, confidence)
    ref = sps.binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
    assert ours.low == pytest.approx(ref.low, abs=1e-12)
    assert ours.high == pytest.approx(ref.high, abs=1e-12)
    assert ours.low <= ours.rate <= ours.high


def test_wilson_known_value():
    iv = wilson_interval(8, 10)
    assert (round(iv.low, 4), round(iv.high, 4)) == (0.4902, 0.9433)
    assert str(iv) == "8/10 (0.80, 0.49-0.94)"


@pytest.mark.parametrize(("k", "n"), [(-1, 10), (11, 10), (0, 0)])
def test_wilson_rejects_bad_counts(k, n):
    with pytest.raises(InvalidInputError, match="successes"):
        wilson_interval(k, n)


def test_mcnemar_closed_forms():
    a = [True] * 6 + [False] * 4 + [True] * 10
    b = [False] * 6 + [False] * 4 + [True] * 10
    t = mcnemar_exact(a, b)
    assert (t.pairs, t.only_a, t.only_b) == (20, 6, 0)
    assert t.p_value == pytest.approx(2 / 2**6) and t.significant
    assert mcnemar_exact(b, a).p_value == t.p_value  # symmetric
    assert (
        mcnemar_exact(a[1:], b[1:]).p_value == pytest.approx(2 / 2**5)
        and not mcnemar_exact(a[1:], b[1:]).significant
    )
    assert mcnemar_exact(a, a).p_value == 1.0


@pytest.mark.parametrize(("only_a", "only_b"), [(3, 9), (7, 7), (1, 12)])
def test_mcnemar_matches_binomial_test(only_a, only_b):
    a = [True] * only_a + [False] * only_b
    b = [False] * only_a + [True] * only_b
    ref = sps.binomtest(only_a, only_a + only_b, 0.5).pvalue
    assert mcnemar_exact(a, b).p_value == pytest.approx(ref, rel=1e-12)


def test_mcnemar_rejects_unpaired():
    with pytest.raises(InvalidInputError, match="equal lengths"):
        mcnemar_exact([True], [True, False])

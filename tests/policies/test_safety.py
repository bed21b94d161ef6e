import numpy as np
import pytest

from manidp.errors import InvalidInputError, ShapeError
from manidp.policies.safety import ActionSafety, SafePolicy, SafetyLimits, UnsafeActionError


@pytest.fixture(scope="module")
def limits():
    return SafetyLimits.for_robot("aloha")


def test_large_jump_is_limited_per_step(limits):
    safety = ActionSafety(limits)
    qpos = np.zeros(14)
    target = qpos.copy()
    target[1] = 0.5  # a 0.5 rad jump of the left shoulder
    a, report = safety(target, qpos)
    assert a[1] == pytest.approx(0.17) and report.step_limited == [1] and report.applied
    a, report = safety(target)  # measured from the previous safe action
    assert a[1] == pytest.approx(0.34)
    a, report = safety(target)
    assert a[1] == pytest.approx(0.5) and not report.applied
    target[6] = 0.0  # grippers are not step-limited
    assert safety(target)[0][6] == 0.0


def test_out_of_range_target_is_clipped(limits):
    safety = ActionSafety(SafetyLimits(limits.lower, limits.upper, max_step=None))
    target = np.asarray(limits.upper) + 1.0
    a, report = safety(target)
    np.testing.assert_array_equal(a, limits.upper)
    assert report.clipped == list(range(14)) and report.largest_change == pytest.approx(1.0)


def test_nan_action_is_refused(limits):
    with pytest.raises(UnsafeActionError, match=r"NaN or inf at indices \[3\]"):
        a = np.zeros(14)
        a[3] = np.nan
        ActionSafety(limits)(a)


def test_bad_limits_and_shapes(limits):
    with pytest.raises(ShapeError, match="14 lower"):
        SafetyLimits((0.0,) * 3, (1.0,) * 3)
    with pytest.raises(InvalidInputError, match="max_step"):
        SafetyLimits(limits.lower, limits.upper, max_step=-1.0)
    with pytest.raises(ShapeError, match="expected \\(14,\\)"):
        ActionSafety(limits)(np.zeros(7))
    assert SafetyLimits.from_dict(limits.to_dict()) == limits


def test_safe_policy_wraps_select_action(limits):
    class Jumpy:
        name = "jumpy"

        def reset(self):
            self.resets = getattr(self, "resets", 0) + 1

        def select_action(self, obs):
            return np.full(14, 0.6)

    policy = SafePolicy(Jumpy(), limits)
    policy.reset()
    a = policy.select_action({"qpos": np.zeros(14)})
    assert np.abs(a[[0, 1, 2, 3, 4, 5]]).max() == pytest.approx(0.17) and policy.last_report.applied
    assert policy.name == "jumpy" and policy.policy.resets == 1

import numpy as np
import pytest

from manidp.errors import InvalidInputError, ShapeError
from manidp.policies.safety import (
    ActionSafety,
    SafePolicy,
    SafetyLimits,
    UnsafeActionError,
    UnsafeStateError,
)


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


def _within(a, limits):
    return bool(np.all(a >= np.asarray(limits.lower)) and np.all(a <= np.asarray(limits.upper)))


def test_a_joint_reported_outside_its_limits_never_leads_the_action_out(limits):
    """The step reference is clamped into the limits first: the old order (clip, then step from a
    qpos outside) left 10 of 15 actions beyond the limit, and qpos 1e6 gave a 1e6 rad action."""
    safety = ActionSafety(limits)
    qpos = np.zeros(14)
    qpos[0] = limits.upper[0] + 0.1  # outside, within the tolerance (the step limit)
    for _ in range(15):
        a, report = safety(np.zeros(14) + 5.0, qpos)
        assert _within(a, limits) and report.qpos_outside == [0]
    assert a[0] == limits.upper[0]
    far = qpos.copy()
    far[0] = 5.0
    safety.reset()
    with pytest.raises(UnsafeStateError, match=r"qpos\[0\] = 5 lies outside"):
        safety(np.zeros(14), far)
    far[0], far[1] = 0.0, 1e6
    with pytest.raises(UnsafeStateError, match=r"qpos\[1\] = 1e\+06"):
        safety(np.zeros(14), far)
    far[1] = np.inf
    with pytest.raises(UnsafeStateError, match=r"NaN or inf at indices \[1\]"):
        safety(np.zeros(14), far)


def test_safe_policy_refuses_a_bad_reading_before_the_policy_runs(limits):
    class Counting:
        calls = 0

        def reset(self):
            pass

        def select_action(self, obs):
            self.calls += 1
            return np.zeros(14)

    policy = SafePolicy(Counting(), limits)
    qpos = np.zeros(14)
    qpos[2] = np.nan
    with pytest.raises(UnsafeStateError):
        policy.select_action({"qpos": qpos})
    assert policy.policy.calls == 0


@pytest.mark.parametrize("max_step", [0.17, 0.01, None])
def test_property_the_output_always_lies_within_the_limits(limits, max_step):
    """Random and adversarial actions and readings (huge, inf, NaN, at and beyond the limits): every
    call either returns an action within the limits or refuses with InvalidInputError."""
    lim = SafetyLimits(limits.lower, limits.upper, max_step)
    lo, hi = np.asarray(lim.lower), np.asarray(lim.upper)
    rng = np.random.default_rng(0)
    specials = np.array([0.0, 1e6, -1e6, 1e300, -1e300, np.inf, -np.inf, np.nan, 5.0, -5.0])

    def sample(k):
        x = rng.uniform(lo - 2.0, hi + 2.0) * rng.choice([1.0, 10.0, 1e3])
        kind = rng.integers(4)
        if kind == 1:  # a few adversarial entries
            idx = rng.choice(14, size=rng.integers(1, 4), replace=False)
            x[idx] = rng.choice(specials, size=idx.size)
        elif kind == 2:  # on the limits, or just past them
            x = np.where(rng.random(14) < 0.5, lo, hi) + rng.choice([0.0, 1e-12, -1e-12, 0.05], size=14)
        return x

    returned = refused = 0
    safety = ActionSafety(lim)
    for episode in range(60):
        for t in range(25):
            action, qpos = sample(0), (sample(1) if rng.random() < 0.8 else None)
            try:
                a, report = safety(action, qpos)
            except InvalidInputError:
                refused += 1
                continue
            returned += 1
            assert a.shape == (14,) and np.isfinite(a).all()
            assert _within(a, lim), (episode, t, a - np.clip(a, lo, hi))
            assert report.applied or np.array_equal(a, action)
        if rng.random() < 0.5:
            safety.reset()
    assert returned > 200 and refused > 100

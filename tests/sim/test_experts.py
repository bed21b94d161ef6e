"""The closed-loop expert and the simulated operator's habits (`manidp.sim.experts`, `teleop`)."""

import numpy as np
import pytest

from manidp.errors import InvalidInputError
from manidp.sim.experts import ClosedLoopExpert, Phase
from manidp.sim.teleop import (
    ARM_INDEX,
    CORRECTION_STD,
    DRIFT_RANGE,
    DURATION_RANGE,
    NOISE_STD_RANGE,
    OperatorStyle,
    SetpointNoise,
)


class Reach:
    """A task stand-in: phase 1 drives every joint to the observed 'object' value, phase 2 waits
    until the observation says the object is grasped, then closes nothing more."""

    class info:
        name = "reach"

    def expert_phases(self, arm, obs, style):
        def to_object(state):
            return np.full(14, state.obs["object_state"][0])

        return [
            Phase("reach", 10, to_object, correct=True),
            Phase("wait", 5, to_object, until=lambda state: state.obs["object_state"][1] > 0, max_wait=4),
        ]


def _obs(value: float, grasped: float = 0.0) -> dict:
    return {"qpos": np.zeros(14), "object_state": np.array([value, grasped])}


def test_style_is_a_pure_function_of_the_seed():
    a, b = OperatorStyle.draw(7, 0.3), OperatorStyle.draw(7, 0.3)
    assert a == b and a != OperatorStyle.draw(8, 0.3)
    assert [a.phase_steps(i, 20) for i in range(5)] == [b.phase_steps(i, 20) for i in range(5)]
    np.testing.assert_array_equal(a.correction(2), b.correction(2))
    assert NOISE_STD_RANGE[0] <= a.noise_std <= NOISE_STD_RANGE[1] and abs(a.drift) <= DRIFT_RANGE


def test_durations_vary_by_a_quarter_and_pauses_are_short():
    styles = [OperatorStyle.draw(seed, 0.5) for seed in range(200)]
    steps = np.array([s.phase_steps(0, 40) for s in styles])
    assert steps.min() >= DURATION_RANGE[0] * 40 - 1 and steps.max() <= DURATION_RANGE[1] * 40 + 1
    assert steps.std() > 4  # uniform over +-25 % of 40: std about 5.8
    pauses = np.array([s.pause_after(1) for s in styles])
    assert 0.2 < np.mean(pauses > 0) < 0.5 and pauses.max() <= 4
    misses = np.array([s.correction(3) for s in styles])
    assert (misses[:, [6, 13]] == 0).all()  # never the grippers
    hit = misses[np.abs(misses).sum(axis=1) > 0][:, ARM_INDEX]
    assert 0.15 < len(hit) / len(styles) < 0.45 and hit.std() == pytest.approx(CORRECTION_STD, rel=0.2)


def test_steady_style_varies_nothing():
    s = OperatorStyle.steady(0.4)
    assert s.phase_steps(0, 17) == 17 and s.pause_after(0) == 0 and not s.correction(0).any()
    assert s.posture_at(0) == s.posture_at(500) == 0.4
    noise = SetpointNoise(s)
    assert not noise().any()


def test_posture_drifts_a_little_and_stays_in_range():
    style = OperatorStyle.draw(3, 0.98)
    values = [style.posture_at(k) for k in range(0, 300, 10)]
    assert all(0.0 <= v <= 1.0 for v in values)
    assert abs(values[-1] - min(1.0, 0.98 + style.drift)) < 1e-12 and values[0] == 0.98


def test_setpoint_noise_is_smooth_with_the_style_std():
    style = OperatorStyle.draw(11, 0.5)
    noise = SetpointNoise(style)
    path = np.array([noise() for _ in range(4000)])
    assert (path[:, [6, 13]] == 0).all()
    assert path[:, ARM_INDEX].std() == pytest.approx(style.noise_std, rel=0.15)
    lag1 = np.corrcoef(path[:-1, 0], path[1:, 0])[0, 1]
    assert lag1 == pytest.approx(style.noise_correlation, abs=0.05)


def test_the_expert_tracks_a_moving_target_and_waits_for_contact():
    expert = ClosedLoopExpert(Reach(), posture=0.2, seed=0, style="steady")
    commands = [expert(_obs(1.0)) for _ in range(10)]
    np.testing.assert_allclose(commands[-1], 1.0)  # min-jerk reaches the target at the phase's end
    assert np.all(np.diff(np.array(commands)[:, 0]) >= 0)
    # the object moves: the expert re-plans toward where it is now
    moved = [expert(_obs(0.5)) for _ in range(5)]
    np.testing.assert_allclose(moved[-1][:6], 0.5)
    # wait: until the grasp is observed, or max_wait steps past the phase's duration
    for _ in range(3):
        expert(_obs(0.5))
        assert not expert.done
    expert(_obs(0.5, grasped=1.0))
    expert(_obs(0.5, grasped=1.0))
    assert expert.done and [name for name, _ in expert.phase_log] == ["reach", "wait"]
    grippers = expert(_obs(2.0))[[6, 13]]
    assert (grippers <= 1.0).all()  # gripper openings stay in [0, 1]


def test_a_wait_ends_after_max_wait_without_contact():
    expert = ClosedLoopExpert(Reach(), posture=0.2, seed=0, style="steady")
    for _ in range(10 + 5 + 4):
        expert(_obs(0.3))
        assert not expert.done
    expert(_obs(0.3))
    assert expert.done


def test_operator_variation_changes_the_demonstration_but_not_its_end():
    a = ClosedLoopExpert(Reach(), posture=0.2, seed=1)
    b = ClosedLoopExpert(Reach(), posture=0.2, seed=2)
    path_a = np.array([a(_obs(1.0, 1.0)) for _ in range(40)])
    path_b = np.array([b(_obs(1.0, 1.0)) for _ in range(40)])
    assert not np.allclose(path_a[:10], path_b[:10])
    np.testing.assert_allclose(path_a[-1][ARM_INDEX], 1.0, atol=0.05)  # noise of a few mrad only
    again = ClosedLoopExpert(Reach(), posture=0.2, seed=1)
    np.testing.assert_array_equal(path_a, [again(_obs(1.0, 1.0)) for _ in range(40)])


def test_bad_expert_settings_are_refused():
    with pytest.raises(InvalidInputError, match="posture"):
        ClosedLoopExpert(Reach(), posture=1.5)
    with pytest.raises(InvalidInputError, match="style"):
        ClosedLoopExpert(Reach(), posture="compatible", style="robotic")


def test_a_one_arm_correction_leaves_the_other_arm_still():
    class OneArm(Reach):
        def expert_phases(self, arm, obs, style):
            return [Phase("reach", 10, lambda state: np.zeros(14), correct="right")]

    for seed in range(40):  # a seed whose style misses this phase
        if OperatorStyle.draw(seed, 0.2).correction(0).any():
            break
    expert = ClosedLoopExpert(OneArm(), posture=0.2, seed=seed)
    expert._noise = SetpointNoise(OperatorStyle.steady(0.2))  # isolate the miss from the noise
    path = np.array([expert(_obs(0.0)) for _ in range(10)])
    assert not path[:, :6].any() and np.abs(path[:, 7:13]).max() > 0

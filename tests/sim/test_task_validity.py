"""DESIGN's validity test of a benchmark task: posture decides success.

The default suite runs a few episodes; the slow-marked test runs the full check on 50 seeds."""

import pytest

from manidp.sim.validate import ValidationConfig, validate_task


def _check(result: dict, compatible: float, incompatible: float) -> None:
    assert result["compatible"] >= compatible
    assert result["incompatible"] <= incompatible
    assert result["idle"] == 0.0
    assert result["replay_agreement"] >= 0.9


def test_box_lifting_quick():
    _check(
        validate_task(ValidationConfig("box_lifting", episodes=3, replays=2), progress=False), 2 / 3, 1 / 3
    )


@pytest.mark.slow
def test_box_lifting_on_50_seeds():
    _check(validate_task(ValidationConfig("box_lifting", episodes=50, replays=10), progress=False), 0.9, 0.5)


def test_plug_removal_quick():
    _check(
        validate_task(ValidationConfig("plug_removal", episodes=3, replays=2), progress=False), 2 / 3, 1 / 3
    )


@pytest.mark.slow
def test_plug_removal_on_50_seeds():
    _check(validate_task(ValidationConfig("plug_removal", episodes=50, replays=10), progress=False), 0.9, 0.5)


def test_plate_wiping_quick():
    _check(
        validate_task(ValidationConfig("plate_wiping", episodes=3, replays=2), progress=False), 2 / 3, 1 / 3
    )


@pytest.mark.slow
def test_plate_wiping_on_50_seeds():
    _check(validate_task(ValidationConfig("plate_wiping", episodes=50, replays=10), progress=False), 0.9, 0.5)

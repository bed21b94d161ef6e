"""The bench's demonstration length: recorded in the demos stage only when it is not the default."""

import pytest

from manidp.bench.config import BenchConfig
from manidp.bench.pipeline import Plan
from manidp.errors import InvalidInputError


def test_whole_episode_demos_are_part_of_the_demos_settings(tmp_path):
    default = Plan(BenchConfig(), tmp_path).demos_settings("box_lifting")
    whole = Plan(BenchConfig(demo_length="episode"), tmp_path).demos_settings("box_lifting")
    assert "length" not in default  # as recorded before the option existed: earlier runs resume
    assert whole == {**default, "length": "episode"}


def test_an_unknown_demo_length_is_refused():
    with pytest.raises(InvalidInputError, match="demo_length must be one of"):
        BenchConfig(demo_length="forever").check()

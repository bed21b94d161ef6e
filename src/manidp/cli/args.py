"""Argument types checked at parse time, and the parser class of every `manidp` command."""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable

ROBOTS = ("aloha", "nova2_xtrainer")


# ------------------------------------------------------------------ argument types (checked at parse time)
def _int(text: str, low: int, what: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if value < low:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def positive_int(text: str) -> int:
    """An integer >= 1."""
    return _int(text, 1, "a positive integer")


def nonnegative_int(text: str) -> int:
    """An integer >= 0."""
    return _int(text, 0, "an integer >= 0")


def _float(text: str, ok: Callable[[float], bool], what: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
    if not math.isfinite(value) or not ok(value):
        raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}")
    return value


def positive_float(text: str) -> float:
    """A finite number > 0."""
    return _float(text, lambda v: v > 0, "a finite number > 0")


def nonnegative_float(text: str) -> float:
    """A finite number >= 0."""
    return _float(text, lambda v: v >= 0, "a finite number >= 0")


def positive_int_list(text: str) -> tuple[int, ...]:
    """'32,64' -> (32, 64): comma-separated positive integers."""
    parts = text.split(",")
    try:
        values = tuple(int(v) for v in parts)
    except ValueError:
        values = ()
    if not values or any(v < 1 for v in values):
        raise argparse.ArgumentTypeError(
            f"expected comma-separated positive integers (e.g. 32,64), got {text!r}"
        )
    return values


def at_least_two(text: str) -> int:
    return _int(text, 2, "an integer >= 2")


class CommandParser(argparse.ArgumentParser):
    """Usage errors as one line (the command, the problem, where to read more), exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def parse_direction(text: str) -> tuple[list[float], str]:
    """'1,0,0:force' -> ([1, 0, 0], 'force'): three finite numbers, not all zero."""
    vec, _, kind = text.partition(":")
    kind = kind or "velocity"
    expected = f"expected X,Y,Z[:velocity|force] (finite, not all zero), got {text!r}"
    try:
        values = [float(v) for v in vec.split(",")]
    except ValueError as err:
        raise argparse.ArgumentTypeError(expected) from err
    if len(values) != 3 or kind not in ("velocity", "force"):
        raise argparse.ArgumentTypeError(expected)
    if not all(math.isfinite(v) for v in values) or not any(values):
        raise argparse.ArgumentTypeError(expected)
    return values, kind

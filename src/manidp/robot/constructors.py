"""The registry of `DualArm` constructors, so that `DualArm.named` / `.aloha` / `.from_mjcf` ...
reach the modules that build robots without importing them: each builder module registers its
constructor under a name when it is imported (`manidp.robot` imports them all), and `DualArm`'s
factory methods look the name up here. This module imports nothing of `manidp.robot`, which keeps
the builders (which import `DualArm`) and `DualArm` free of an import circle.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

_CONSTRUCTORS: dict[str, Callable[..., Any]] = {}


def register(name: str) -> Callable[[Callable[..., Any]], Callable[..., Any]]:
    """Decorator: record `fn` as the constructor `name` (a second registration replaces the first)."""

    def add(fn: Callable[..., Any]) -> Callable[..., Any]:
        _CONSTRUCTORS[name] = fn
        return fn

    return add


def construct(key: str, /, *args: Any, **kwargs: Any) -> Any:
    """Call the constructor registered as `key` with the other arguments."""
    try:
        fn = _CONSTRUCTORS[key]
    except KeyError:
        raise LookupError(
            f"no DualArm constructor {key!r} is registered (known: {sorted(_CONSTRUCTORS)}); "
            "import manidp.robot, which registers the built-in ones"
        ) from None
    return fn(*args, **kwargs)


def registered() -> tuple[str, ...]:
    """The names of the registered constructors, sorted."""
    return tuple(sorted(_CONSTRUCTORS))

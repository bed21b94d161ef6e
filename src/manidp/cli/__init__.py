"""The `manidp` command. Each command group has its own module owning its parsers and handlers
(`register(sub)` adds them); every handler maps its flags onto the library's typed configs."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from manidp import __version__
from manidp.cli import (
    analysis,
    bench,
    conversion,
    deployment,
    evaluation,
    profiles,
    simulation,
    training,
)
from manidp.cli.args import CommandParser
from manidp.errors import ManidpError

GROUPS = (bench, profiles, analysis, simulation, training, evaluation, deployment, conversion)


def build_parser() -> CommandParser:
    """The `manidp` parser with every group's commands."""
    parser = CommandParser(prog="manidp", description="ManiDP: manipulability-aware diffusion policy tools.")
    parser.add_argument("--version", action="version", version=f"manidp {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=CommandParser)
    for group in GROUPS:
        group.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run one command; its exit status. Expected failures (bad input, unreadable or unwritable
    files: ManidpError and OSError) print one line `manidp COMMAND: error: ...` and return 2; an
    interrupt returns 130; any other exception is a bug and keeps its traceback."""
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ManidpError as err:
        return _fail(args.command, str(err))
    except OSError as err:
        return _fail(args.command, _os_message(err))
    except KeyboardInterrupt:
        print(f"manidp {args.command}: interrupted", file=sys.stderr)
        return 130


def _fail(command: str, message: str) -> int:
    one_line = " ".join(message.split())
    print(f"manidp {command}: error: {one_line}", file=sys.stderr)
    return 2


def _os_message(err: OSError) -> str:
    """'PATH: reason' for an OSError (the path it names, the system's reason)."""
    where = " -> ".join(str(f) for f in (err.filename, err.filename2) if f is not None)
    reason = err.strerror or str(err)
    return f"{where}: {reason}" if where else reason

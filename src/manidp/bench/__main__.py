"""`python -m manidp.bench ...`: the `bench` sub-command on its own (until `manidp bench` is wired)."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from manidp.bench.command import add_parser
from manidp.errors import ManidpError


class _Parser(argparse.ArgumentParser):
    """Usage errors as one line naming the problem, exit status 2 (as the `manidp` command)."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="manidp", description="ManiDP benchmark")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND", parser_class=_Parser)
    add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """`python -m manidp.bench ARGS` runs `manidp bench ARGS`; expected failures print one line
    `manidp bench: error: ...` and return 2, an interrupt returns 130."""
    args = build_parser().parse_args(["bench", *(sys.argv[1:] if argv is None else argv)])
    try:
        return args.func(args)
    except ManidpError as err:
        print(f"manidp bench: error: {' '.join(str(err).split())}", file=sys.stderr)
        return 2
    except OSError as err:
        print(f"manidp bench: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("manidp bench: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

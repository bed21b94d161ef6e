"""Atomic file writes: write to a temporary file in the same folder, then rename."""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path next to `path`; rename it onto `path` if the block succeeds.

    A crash or exception inside the block leaves any existing file at `path` untouched.
    The temporary keeps the target's suffix, so writers that pick a format from it work.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=f".tmp{path.suffix}", dir=path.parent)
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp_path, 0o666 & ~umask)  # mkstemp creates 0600; give the usual permissions
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def write_atomic(path: str | os.PathLike, write: Callable[[Path], None]) -> Path:
    """Call `write(tmp_path)` and move the result onto `path` atomically."""
    with atomic_path(path) as tmp:
        write(tmp)
    return Path(path)


def write_text_atomic(path: str | os.PathLike, text: str) -> Path:
    return write_atomic(path, lambda p: p.write_text(text, encoding="utf-8"))


def write_json_atomic(path: str | os.PathLike, obj: Any) -> Path:
    """Write `obj` as indented JSON (floats round-trip exactly)."""
    return write_text_atomic(path, json.dumps(obj, indent=2, allow_nan=False) + "\n")


def read_json(path: str | os.PathLike, what: str) -> Any:
    """Parse a JSON file; a missing or malformed file raises FileFormatError naming `what`."""
    from manidp.errors import FileFormatError

    path = Path(path)
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError as err:
        raise FileFormatError(f"no {what} file at {path}") from err
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise FileFormatError(f"{path} is not a valid {what} JSON file ({err})") from err


def prepare_output_dir(path: str | os.PathLike, what: str = "output folder") -> Path:
    """Create the folder `path` (and its parents) and check that files can be written into it; a
    file in its place, a missing permission or another OS error raises FileAccessError naming it."""
    from manidp.errors import FileAccessError

    path = Path(path)
    if path.exists() and not path.is_dir():
        raise FileAccessError(f"{what} {path} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise FileAccessError(f"cannot create the {what} {path} ({err.strerror or err})") from err
    if not os.access(path, os.W_OK | os.X_OK):
        raise FileAccessError(f"{what} {path} is not writable")
    return path


def read_jsonl(
    path: str | os.PathLike,
    what: str,
    drop_torn_tail: bool = True,
    check: Callable[[Any], None] | None = None,
) -> list[Any]:
    """The JSON values of a JSON-lines file, one per line (empty when there is no file).

    A malformed or unterminated last line (a writer killed mid-line), or one that `check` refuses
    (it raises ValueError saying why), is removed from the file when `drop_torn_tail`; such a line
    elsewhere raises FileFormatError naming the file and line."""
    from manidp.errors import FileFormatError

    path = Path(path)
    if not path.exists():
        return []
    try:
        lines = path.read_text(encoding="utf-8").splitlines(keepends=True)
    except UnicodeDecodeError as err:
        raise FileFormatError(f"{path} is not a {what} file (not UTF-8 text: {err})") from err
    rows = []
    for i, line in enumerate(lines):
        try:
            if not line.endswith("\n"):
                raise ValueError("unterminated line")
            row = json.loads(line, parse_constant=_refuse_constant)
            if check is not None:
                check(row)
            rows.append(row)
        except ValueError as err:
            if i == len(lines) - 1 and drop_torn_tail:
                rewrite_lines(path, lines[:-1])
                break
            raise FileFormatError(f"{path}, line {i + 1}, is not valid {what} JSON ({err})") from err
    return rows


def _refuse_constant(name: str) -> Any:
    raise ValueError(f"{name} is not valid JSON")


def rewrite_lines(path: str | os.PathLike, lines: list[str]) -> Path:
    """Replace a text file's lines (atomic)."""
    return write_text_atomic(path, "".join(lines))


def files_fingerprint(paths: list[str | os.PathLike]) -> str:
    """SHA-256 (hex) over the names and contents of files: equal only for the same files."""
    import hashlib

    h = hashlib.sha256()
    for p in paths:
        p = Path(p)
        h.update(p.name.encode() + b"\0")
        with p.open("rb") as f:
            for block in iter(lambda: f.read(1 << 20), b""):
                h.update(block)
        h.update(b"\0")
    return h.hexdigest()

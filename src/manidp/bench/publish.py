"""`manidp bench --publish DIR`: a finished benchmark's report in a form fit for a repository.

Copies OUT/report.md, OUT/results.csv and every picture report.md shows into DIR, the PNGs
reduced to a palette of `colors` colours (line plots lose nothing visible; files shrink about
3x), and rewrites the video links, which point into the run folder, as plain text naming them.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

from PIL import Image

from manidp.errors import InvalidInputError
from manidp.utils.io import atomic_path, prepare_output_dir, write_text_atomic

PICTURE = re.compile(r"!\[[^\]]*\]\(([^)\s]+\.png)\)")
LINK = re.compile(r"(?<!!)\[([^\]]+)\]\(([^)\s]+)\)")


def compact_png(src: Path, dest: Path, colors: int = 64) -> Path:
    """`src` re-encoded with an adaptive palette of `colors` colours, written atomically to `dest`."""
    with Image.open(src) as im:
        small = im.convert("RGB").quantize(colors=colors, method=Image.Quantize.MEDIANCUT)
    with atomic_path(dest) as tmp:
        small.save(tmp, format="PNG", optimize=True)
    return dest


def _unlink_runs(markdown: str) -> str:
    """'[text](rel/path.mp4)' -> 'text (in the run folder: rel/path.mp4)': the run folder is not
    published, so a link would dangle."""
    return LINK.sub(lambda m: f"{m.group(1)} (in the run folder: `{m.group(2)}`)", markdown)


def publish_report(out: str | Path, dest: str | Path, colors: int = 64) -> list[Path]:
    """Copy the report of the benchmark folder `out` into `dest`; the files written."""
    out = Path(out)
    report = out / "report.md"
    if not report.is_file():
        raise InvalidInputError(f"{out} has no report.md: run `manidp bench --out {out}` to the end first")
    if not 2 <= colors <= 256:
        raise InvalidInputError(f"colors must be in 2..256, got {colors}")
    dest = prepare_output_dir(dest, "publish folder")
    if dest.resolve() == out.resolve():
        raise InvalidInputError(f"the publish folder must differ from the run folder {out}")
    text = report.read_text()
    written = []
    for name in dict.fromkeys(PICTURE.findall(text)):
        if Path(name).name != name:
            raise InvalidInputError(f"{report} shows {name} outside its own folder; expected a file name")
        src = out / name
        if not src.is_file():
            raise InvalidInputError(f"{report} shows {name}, which is not in {out}")
        written.append(compact_png(src, dest / name, colors))
    written.append(write_text_atomic(dest / "report.md", _unlink_runs(text)))
    if (out / "results.csv").is_file():
        with atomic_path(dest / "results.csv") as tmp:
            shutil.copyfile(out / "results.csv", tmp)
        written.append(dest / "results.csv")
    return written

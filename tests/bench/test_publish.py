"""`manidp bench --publish`: a finished report copied with compact pictures and no dangling links."""

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
import numpy as np
import pytest
from PIL import Image

from manidp.bench.publish import publish_report
from manidp.cli import main
from manidp.errors import InvalidInputError


def _run_folder(tmp_path):
    out = tmp_path / "run"
    out.mkdir()
    fig, ax = plt.subplots(figsize=(4, 3))
    t = np.linspace(0, 1, 200)
    ax.plot(t, np.sin(6 * t), label="SPD-GMR")
    ax.plot(t, np.cos(6 * t), "--", label="GMM-GMR")
    ax.legend()
    fig.savefig(out / "fig5_box_lifting.png", dpi=120)
    plt.close(fig)
    (out / "unused.png").write_bytes(b"not shown in the report")
    (out / "report.md").write_text(
        "# Report\n\n![fig5_box_lifting](fig5_box_lifting.png)\n\n"
        "- [DP: episode_30000.mp4](box_lifting/eval/dp/seeds_30000-30009/videos/episode_30000.mp4)\n"
    )
    (out / "results.csv").write_text("task,method,msr\nbox_lifting,dp,0.8\n")
    return out


def test_publish_copies_the_report_with_compact_pictures(tmp_path):
    out = _run_folder(tmp_path)
    dest = tmp_path / "docs"
    written = publish_report(out, dest)
    assert sorted(p.name for p in written) == ["fig5_box_lifting.png", "report.md", "results.csv"]
    assert not (dest / "unused.png").exists()
    original = np.asarray(Image.open(out / "fig5_box_lifting.png").convert("RGB"), dtype=float)
    with Image.open(dest / "fig5_box_lifting.png") as im:
        assert im.mode == "P"  # a palette image
        compact = np.asarray(im.convert("RGB"), dtype=float)
    assert compact.shape == original.shape
    assert np.abs(compact - original).mean() < 2.0  # of 255: the picture is unchanged to the eye
    text = (dest / "report.md").read_text()
    assert "![fig5_box_lifting](fig5_box_lifting.png)" in text
    assert "](box_lifting/" not in text  # the video link would dangle outside the run folder
    assert "DP: episode_30000.mp4 (in the run folder: `box_lifting/eval/dp/" in text
    assert (dest / "results.csv").read_text() == (out / "results.csv").read_text()


def test_publish_refuses_unfinished_runs_and_missing_pictures(tmp_path, capsys):
    with pytest.raises(InvalidInputError, match=r"has no report\.md"):
        publish_report(tmp_path / "nothing", tmp_path / "docs")
    out = _run_folder(tmp_path)
    (out / "fig5_box_lifting.png").unlink()
    assert main(["bench", "--out", str(out), "--publish", str(tmp_path / "docs")]) == 2
    err = capsys.readouterr().err
    assert "fig5_box_lifting.png" in err and len(err.strip().splitlines()) == 1


def test_publish_from_the_command_line(tmp_path, capsys):
    out = _run_folder(tmp_path)
    assert main(["bench", "--out", str(out), "--publish", str(tmp_path / "docs")]) == 0
    assert "published 3 files" in capsys.readouterr().out
    assert (tmp_path / "docs" / "report.md").is_file()

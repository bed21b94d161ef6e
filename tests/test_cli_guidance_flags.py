"""eval's guidance flags for the variants beyond the paper: bad values give one line, status 2."""

import pytest

from manidp.cli import main


@pytest.mark.parametrize(
    ("extra", "expected"),
    [
        (["--window", "0"], "argument --window"),
        (["--window", "two"], "argument --window"),
        (["--variant", "paper_plus"], "argument --variant"),
    ],
)
def test_bad_guidance_flags_give_one_line(tmp_path, capsys, extra, expected):
    argv = ["eval", "--task", "box_lifting", "--policy", str(tmp_path), "--out", str(tmp_path / "ev"), *extra]
    with pytest.raises(SystemExit) as exc:
        main(argv)
    lines = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2
    assert len(lines) == 1 and lines[0].startswith("manidp ") and expected in lines[0], lines

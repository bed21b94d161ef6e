"""`manidp eval`'s safety flags: --max-step without --safety is refused before anything is loaded
(it was silently ignored)."""

from manidp.cli import main


def test_max_step_without_safety_is_refused_in_one_line(tmp_path, capsys):
    argv = ["eval", "--task", "box_lifting", "--policy", str(tmp_path / "none"), "--out", str(tmp_path / "e")]
    rc = main([*argv, "--max-step", "0.01"])
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1
    assert "--max-step 0.01 needs --safety ROBOT" in err
    assert not (tmp_path / "e").exists()

"""`manidp serve`'s arguments: a port outside the TCP range is refused at parse time, in one line
(70000 was printed as tcp://127.0.0.1:70000 while the socket listened on 70000 mod 65536 = 4464)."""

import pytest

from manidp.cli import main


@pytest.mark.parametrize("port", ["70000", "65536", "-1", "http"])
def test_serve_refuses_a_port_outside_1_65535(port, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["serve", "--policy", str(tmp_path), "--port", port])
    err = capsys.readouterr().err
    assert exc.value.code == 2 and len(err.strip().splitlines()) == 1
    assert f"argument --port: expected a TCP port 1..65535 (0: a free one), got '{port}'" in err


def test_serve_refuses_a_message_limit_too_small_to_hold_a_request(tmp_path, capsys):
    rc = main(["serve", "--policy", str(tmp_path), "--max-message-mb", "0.0001"])
    assert rc == 2 and "max_message_bytes must be an integer >= 1024, got 104" in capsys.readouterr().err

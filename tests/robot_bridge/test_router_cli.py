"""`handover-console router` refuses bad input with one line and a non-zero exit (no traceback)."""

from __future__ import annotations

import socket

import pytest

from server.cli import main


def fails(*argv: str) -> str:
    with pytest.raises(SystemExit) as exit_:
        main(["router", *argv])
    message = str(exit_.value.code)
    assert "\n" not in message and message.startswith("handover-console router: error: "), message
    assert ".rs:" not in message  # no Rust source locations
    return message


def test_bad_files_endpoints_and_a_busy_port_get_one_line(tmp_path):
    broken = tmp_path / "router.json5"
    broken.write_text("{ mode: ")
    assert str(broken) in fails("--config", str(broken))
    assert "does not exist" in fails("--config", str(tmp_path / "none.json5"))
    assert "'nope'" in fails("--listen", "nope")
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        assert "Address already in use" in fails("--listen", f"tcp/127.0.0.1:{busy.getsockname()[1]}")

"""`handover-console bridge` reports bad arguments as one clear line, before opening any link."""

from __future__ import annotations

import pytest

from server.cli import main


@pytest.mark.parametrize(
    "argv, fragment",
    [
        (["bridge", "--robot", "fetch1"], "--connect ENDPOINT"),
        (["bridge", "--robot", "a/b", "--listen", "tcp/127.0.0.1:0"], "robot id"),
        (["bridge", "--robot", "f", "--backend", "replay", "--listen", "tcp/127.0.0.1:0"], "--file"),
        (
            [
                "bridge",
                "--robot",
                "f",
                "--backend",
                "replay",
                "--file",
                "/nonexistent.csv",
                "--listen",
                "tcp/127.0.0.1:0",
            ],
            "nonexistent.csv",
        ),
        (["bridge", "--robot", "f", "--listen", "127.0.0.1:7447"], "proto"),
        (["bridge", "--robot", "f", "--listen", "tcp/127.0.0.1:0", "--rate", "0"], "rate"),
        (["bridge", "--robot", "f", "--listen", "tcp/127.0.0.1:0", "--heartbeat-timeout", "2"], "heartbeat"),
        (
            ["bridge", "--robot", "f", "--listen", "tcp/127.0.0.1:0", "--zenoh-config", "/no/such.json5"],
            "such.json5",
        ),
    ],
)
def test_bad_arguments_exit_with_a_clear_message(argv, fragment):
    with pytest.raises(SystemExit) as info:
        main(argv)
    message = str(info.value.code)
    assert message.startswith("handover-console bridge: error: ") and fragment in message, message

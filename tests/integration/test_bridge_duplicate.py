"""A second bridge started with a robot id that is already served stops with a clear error; the first goes on."""

from __future__ import annotations

import subprocess
import sys

import pytest

from policy.vocabulary import Control
from tests.integration.bridge_rig import REPO, endpoint, free_port, start_bridge_and_observer, write_fact_file

pytestmark = pytest.mark.integration


def test_a_second_bridge_for_the_same_robot_id_exits_and_the_first_keeps_serving(tmp_path):
    fact = write_fact_file(tmp_path / "p5.csv")
    first, observer = start_bridge_and_observer("fetch1", "replay", "--file", str(fact))
    try:
        second = subprocess.run(
            [
                sys.executable,
                "-m",
                "server.cli",
                "bridge",
                "--backend",
                "replay",
                "--file",
                str(fact),
                "--robot",
                "fetch1",
                "--connect",
                first.endpoint,
                "--listen",
                endpoint(free_port()),
                "--log-level",
                "ERROR",
            ],
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=30,
        )
        assert second.returncode != 0
        assert "robot id 'fetch1' is already served by another bridge" in second.stderr
        assert first.proc.poll() is None
        ack = observer.client.send_and_wait(Control.RESUME, timeout=2.0)
        assert ack is not None and ack.accepted
    finally:
        observer.close()
        first.stop()

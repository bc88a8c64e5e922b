"""`handover-console demo --secure`: the demo's server and sim robot talk over the shipped secure configs
(mutual TLS, passwords, access control) with TEST-ONLY material made at start and removed at the end."""

from __future__ import annotations

import re
import signal
from pathlib import Path

import httpx
import pytest

from tests.integration.bridge_rig import REPO, wait_until
from tests.integration.test_server_demo import start_demo

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def test_demo_secure_runs_the_robot_over_the_shipped_secure_link_and_cleans_up(tmp_path):
    proc, lines = start_demo(tmp_path / "demo.db", REPO, None, "--secure")
    try:
        text = lambda: "".join(lines)  # noqa: E731
        wait_until(lambda: "secure link:" in text() or proc.poll() is not None, 60, "the demo's secure link")
        folder = Path(re.search(r"TEST-ONLY keys in (\S+)\)", text()).group(1))
        server_config = (folder / "server.json5").read_text()
        assert 'protocols: ["tls"]' in server_config and 'default_permission: "deny"' in server_config
        assert "CHANGE-ME" not in (folder / "credentials.txt").read_text()  # fresh random passwords
        assert (folder / "credentials.txt").stat().st_mode & 0o077 == 0
        operator = re.search(r"operator:\s+(http://127\.0\.0\.1:\d+)/\?token=(\S+)", text())
        with httpx.Client(base_url=operator.group(1), timeout=10) as http:
            robot = wait_until(
                lambda: next((r for r in http.get("/api/health").json()["robots"] if r["alive"]), None),
                30,
                "the sim robot attached over TLS (its info answered through the access control)",
                poll=0.1,
            )
            assert robot["robot_id"] == "fetch1" and robot["link_problem"] is None
            headers = {"Authorization": f"Bearer {operator.group(2)}", "X-Client-Id": "tab1"}
            hold = http.post("/api/robots/fetch1/control", json={"control": "HOLD"}, headers=headers)
            assert hold.status_code == 200, hold.text

            def acked():
                last = http.get("/api/robots/fetch1", headers=headers).json()["last_command"]
                return (
                    last
                    if last and last["command_id"] == hold.json()["command_id"] and last["acked"] is not None
                    else None
                )

            assert wait_until(acked, 5, "the robot's ack over the secure link")["acked"] is not None
        proc.send_signal(signal.SIGINT)
        assert proc.wait(20) == 0, text()
        assert not folder.exists()  # the TEST-ONLY keys are gone with the demo
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

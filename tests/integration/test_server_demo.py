"""`handover-console demo --port 0 --no-open`: prints working operator/observer URLs, finds its sim robot,
and shuts everything (server and bridge) down cleanly on Ctrl-C."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading

import httpx
import pytest

from tests.integration.bridge_rig import REPO, wait_until

pytestmark = pytest.mark.integration


def start_demo(db, cwd=REPO, env: dict | None = None, *extra: str) -> tuple[subprocess.Popen, list[str]]:
    """`handover-console demo` in a subprocess (db None: no --db); its output lines are collected as they come."""
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "server.cli",
            "demo",
            "--port",
            "0",
            "--no-open",
            "--no-scene",
            *(["--db", str(db)] if db is not None else []),
            *extra,
        ],
        cwd=cwd,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        env={**(os.environ if env is None else env), "PYTHONUNBUFFERED": "1"},
    )
    lines: list[str] = []
    threading.Thread(
        target=lambda: [lines.append(raw.decode(errors="replace")) for raw in proc.stdout], daemon=True
    ).start()
    return proc, lines


def test_demo_prints_urls_runs_a_sim_robot_and_stops_on_ctrl_c(tmp_path):
    proc, lines = start_demo(tmp_path / "demo.db")
    try:
        text = lambda: "".join(lines)  # noqa: E731
        wait_until(
            lambda: "bridge pid" in text() or proc.poll() is not None, 60, "the demo's URLs", poll=0.05
        )
        operator = re.search(r"operator:\s+(http://127\.0\.0\.1:\d+/\?token=(\S+))", text())
        observer = re.search(r"observer:\s+(http://127\.0\.0\.1:\d+/observer\.html\?token=(\S+))", text())
        assert operator and observer, text()
        bridge_pid = int(re.search(r"bridge pid (\d+)", text()).group(1))
        base = operator.group(1).split("/?")[0]
        with httpx.Client(base_url=base, timeout=10) as http:
            wait_until(
                lambda: any(r["alive"] for r in http.get("/api/health").json()["robots"]), 30, "the sim robot"
            )
            me = http.get("/api/me", headers={"Authorization": f"Bearer {observer.group(2)}"})
            assert me.json() == {"role": "observer"}
        proc.send_signal(signal.SIGINT)
        assert proc.wait(20) == 0, text()
        wait_until(
            lambda: not os.path.exists(f"/proc/{bridge_pid}") or _zombie(bridge_pid), 10, "the bridge to exit"
        )
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def _zombie(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split()[2] == "Z"
    except OSError:
        return True


def test_the_sim_bridge_does_not_outlive_a_killed_demo(tmp_path):
    proc, lines = start_demo(tmp_path / "d.db")
    try:
        wait_until(
            lambda: "bridge pid" in "".join(lines) or proc.poll() is not None,
            60,
            "the demo's bridge",
            poll=0.05,
        )
        bridge_pid = int(re.search(r"bridge pid (\d+)", "".join(lines)).group(1))
        proc.kill()
        proc.wait(10)
        wait_until(lambda: _zombie(bridge_pid), 10, "the orphaned bridge to exit")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()

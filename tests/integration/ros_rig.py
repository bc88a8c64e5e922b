"""Helpers for the ROS backend tests: a real roscore on a free port, the fake Fetch node, a test config.

Everything is real: `roscore -p PORT` with a scratch ROS_HOME, rospy nodes as `/usr/bin/python3`
subprocesses in their own process groups (killed as groups), waits on deadlines. A missing ROS install
fails the test (scripts/install-ros.sh installs it), it never skips.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import time
import xmlrpc.client
from pathlib import Path

import pytest

from tests.integration.bridge_rig import REPO, free_port, wait_until

ROS_PYTHON = "/usr/bin/python3"
ROS_STARTUP_TIMEOUT_S = 30.0  # roscore + a rospy node on a busy 2-core machine
# Faster than a Fetch so that a whole episode runs in a few seconds; everything else is the defaults.
TEST_CONFIG = """\
[ros]
max_linear = 1.0
max_angular = 2.0
max_joint_speed = 2.0
gain = 6.0
exchange_s = 0.3
startup_timeout_s = 20.0
"""


def _kill_group(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, signal.SIGTERM)
            proc.wait(timeout=5)
        except (ProcessLookupError, subprocess.TimeoutExpired):
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()


class RosMaster:
    """`roscore -p PORT`; `env` holds ROS_MASTER_URI and ROS_HOME for the processes that use it."""

    def __init__(self, home: Path):
        roscore = shutil.which("roscore")
        if roscore is None or not Path(ROS_PYTHON).exists():
            raise AssertionError("ROS 1 is not installed: run 'bash scripts/install-ros.sh' as root")
        self.port = free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        home.mkdir(parents=True, exist_ok=True)
        self.env = {**os.environ, "ROS_MASTER_URI": self.uri, "ROS_HOME": str(home), "ROS_LOG_DIR": str(home)}
        self.env.pop("ROS_IP", None)
        self.env["ROS_HOSTNAME"] = "127.0.0.1"
        self.log = home / "roscore.log"
        with open(self.log, "wb") as out:
            self.proc = subprocess.Popen(
                [roscore, "-p", str(self.port)],
                env=self.env,
                stdout=out,
                stderr=subprocess.STDOUT,
                start_new_session=True,
            )
        try:
            wait_until(self._online, ROS_STARTUP_TIMEOUT_S, f"roscore on port {self.port}", poll=0.05)
        except AssertionError:
            self.stop()
            raise AssertionError(f"roscore did not come up:\n{self.log.read_text()[-2000:]}") from None

    def _online(self) -> bool:
        if self.proc.poll() is not None:
            raise AssertionError(f"roscore exited:\n{self.log.read_text()[-2000:]}")
        try:
            code, _, _ = xmlrpc.client.ServerProxy(self.uri).getPid("/test")
            return code == 1
        except OSError:
            return False

    def stop(self) -> None:
        _kill_group(self.proc)


class FakeFetchProcess:
    """`/usr/bin/python3 -m robot_bridge.ros.fake_fetch` on `master`; `commands()` reads what it received."""

    def __init__(self, master: RosMaster, config: Path, *extra: str):
        self.record = config.parent / f"fake-fetch-{free_port()}.jsonl"
        env = {**master.env, "PYTHONPATH": str(REPO), "PYTHONUNBUFFERED": "1"}
        cmd = [
            ROS_PYTHON,
            "-m",
            "robot_bridge.ros.fake_fetch",
            "--config",
            str(config),
            "--record",
            str(self.record),
        ]
        self.proc = subprocess.Popen(
            [*cmd, *extra],
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        line = self.proc.stdout.readline()  # blocks until ready (or the node dies)
        if json.loads(line or "{}").get("k") != "ready":
            rest = self.proc.stdout.read() if self.proc.poll() is not None else ""
            self.stop()
            raise AssertionError(f"the fake Fetch did not start: {line}{rest}")

    def commands(self, what: str | None = None, since: float = 0.0) -> list[dict]:
        if not self.record.exists():
            return []
        rows = [json.loads(line) for line in self.record.read_text().splitlines() if line.endswith("}")]
        return [r for r in rows if r["t"] >= since and (what is None or r["what"] == what)]

    def zero_twist_since(self, since: float) -> dict | None:
        return next((r for r in self.commands("twist", since) if r["values"] == [0.0, 0.0]), None)

    def stop(self) -> None:
        _kill_group(self.proc)


def write_test_config(directory: Path, extra: str = "") -> Path:
    path = directory / "ros.toml"
    path.write_text(TEST_CONFIG + extra)
    return path


def wait_observed(backend, timeout: float = 20.0) -> None:
    """Until tf and joint states from the (fake) robot have come through the adapter."""
    wait_until(
        lambda: backend.channel.robot().base and backend.channel.robot().joints,
        timeout,
        "tf and joint_states through the adapter",
    )


def wait_idle(backend, timeout: float, what: str, step_s: float = 0.02) -> None:
    """Step a backend in this thread (as the bridge does) until its primitive is over."""
    deadline = time.monotonic() + timeout
    while backend.state().primitive is not None:
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}: {backend.state()}")
        backend.step(step_s)
        time.sleep(step_s)


@pytest.fixture(scope="module")
def ros_master(tmp_path_factory):
    """One roscore per test module (a fresh fake Fetch per test is enough isolation)."""
    master = RosMaster(tmp_path_factory.mktemp("ros_home"))
    yield master
    master.stop()


def use_master(monkeypatch, master: RosMaster) -> None:
    """Point this process (and the adapters and bridges it starts) at `master`."""
    for name in ("ROS_MASTER_URI", "ROS_HOME", "ROS_LOG_DIR", "ROS_HOSTNAME"):
        monkeypatch.setenv(name, master.env[name])

"""Helpers for the bridge integration tests: free ports, a bridge subprocess, a collecting client.

Everything is real: the bridge runs as `python -m server.cli bridge ...` in its
own process, sessions are Zenoh peers on loopback with multicast off, and tests
wait on deadlines for what they expect instead of sleeping.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

from robot_bridge.client import RobotClient
from robot_bridge.link import LinkConfig, open_session

REPO = Path(__file__).resolve().parents[2]
STARTUP_TIMEOUT_S = 20.0  # a cold Python + Zenoh start on a busy 2-core machine
# The test side usually dials before the bridge listens; Zenoh's default first retry is after 1 s, then 2 s.
FAST_RETRY = {"connect/retry": {"period_init_ms": 50, "period_max_ms": 500, "period_increase_factor": 2}}


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


def wait_until(predicate: Callable[[], object], timeout: float, what: str, poll: float = 0.005):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(poll)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


class BridgeProcess:
    """`handover-console bridge` in a subprocess listening on a free loopback port."""

    def __init__(self, robot_id: str, backend: str, *extra: str, scheme: str = "tcp"):
        self.robot_id = robot_id
        self.port = free_port()
        self.endpoint = f"{scheme}/127.0.0.1:{self.port}"
        cmd = [
            sys.executable,
            "-m",
            "server.cli",
            "bridge",
            "--backend",
            backend,
            "--robot",
            robot_id,
            "--listen",
            self.endpoint,
            "--log-level",
            "WARNING",
            *extra,
        ]
        self.proc = subprocess.Popen(
            cmd,
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            env={**os.environ, "PYTHONUNBUFFERED": "1"},
        )

    def output(self) -> str:
        if self.proc.poll() is None:
            self.stop()
        return self.proc.stdout.read().decode(errors="replace") if self.proc.stdout else ""

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


class Collector:
    """A thread-safe list of everything one kind of callback delivered."""

    def __init__(self) -> None:
        self.items: list = []
        self._lock = threading.Lock()

    def __call__(self, item) -> None:
        with self._lock:
            self.items.append(item)

    def snapshot(self) -> list:
        with self._lock:
            return list(self.items)

    def wait_for(self, predicate: Callable[[object], bool], timeout: float, what: str):
        return wait_until(lambda: next((i for i in self.snapshot() if predicate(i)), None), timeout, what)


class Observer:
    """A test-side session with a `RobotClient` that records state, events, poses and liveliness."""

    def __init__(
        self,
        bridge_endpoint: str,
        robot_id: str,
        config_file: Path | None = None,
        server_id: str | None = None,
        scheme: str = "tcp",
        also_connect: tuple[str, ...] = (),
    ):
        self.endpoint = f"{scheme}/127.0.0.1:{free_port()}"
        link = LinkConfig(
            connect=(bridge_endpoint, *also_connect),
            listen=(self.endpoint,),
            config_file=config_file,
            extra=FAST_RETRY,
        )
        self.session = open_session(link)
        self.client = RobotClient(self.session, robot_id, server_id=server_id)
        self.states, self.events, self.poses, self.acks, self.alive = (Collector() for _ in range(5))
        self.client.on_state(self.states)
        self.client.on_event(self.events)
        self.client.on_pose(self.poses)
        self.client.on_ack(self.acks)
        self.client.on_robot_liveliness(self.alive)

    def wait_robot_alive(self, timeout: float = STARTUP_TIMEOUT_S) -> None:
        wait_until(
            lambda: self.alive.snapshot() and self.alive.snapshot()[-1],
            timeout,
            "the robot's liveliness token",
        )

    def close(self) -> None:
        self.client.close()
        self.session.close()


def write_fact_file(path: Path, rows: int = 300, episodes: int = 3) -> Path:
    """A FACT CSV whose episodes walk through every phase (the shared builder in tests/conftest.py)."""
    from policy.fact_csv import write_fact_csv
    from tests.conftest import make_fact_session

    write_fact_csv(make_fact_session(name=path.stem, rows=rows, episodes=episodes), path)
    return path


def start_bridge_and_observer(
    robot_id: str,
    backend: str,
    *extra: str,
    config_file: Path | None = None,
    server_id: str | None = None,
    scheme: str = "tcp",
) -> tuple[BridgeProcess, Observer]:
    bridge = BridgeProcess(robot_id, backend, *extra, scheme=scheme)
    observer = None
    try:
        observer = Observer(
            bridge.endpoint, robot_id, config_file=config_file, server_id=server_id, scheme=scheme
        )
        wait_until(
            lambda: bridge.proc.poll() is not None or (observer.alive.snapshot() or [False])[-1],
            STARTUP_TIMEOUT_S,
            "the robot's liveliness token",
        )
        if bridge.proc.poll() is not None:
            raise AssertionError(f"bridge exited with {bridge.proc.returncode}:\n{bridge.output()}")
    except BaseException:
        if observer is not None:
            observer.close()
        bridge.stop()
        raise
    return bridge, observer


def start_server_stub(
    bridge: BridgeProcess, primitive: str = "APPROACH", otp: str = "LEFT"
) -> subprocess.Popen:
    """tests/integration/bridge_server_stub.py commanding `primitive` on the bridge's robot, once it reports
    MOVING (the caller kills it to play a lost server). A stub that fails to start is killed here."""
    stub = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "tests.integration.bridge_server_stub",
            bridge.endpoint,
            "fetch1",
            primitive,
            otp,
        ],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    line = stub.stdout.readline().strip()  # blocks until the stub reports (or dies)
    if line != "MOVING":
        said = stub.stdout.read() if stub.poll() is not None else ""
        stub.kill()
        stub.wait()
        raise AssertionError(f"server stub said {line!r}: {said}")
    return stub

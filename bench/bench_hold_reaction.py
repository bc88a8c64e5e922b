"""Robot reaction to a lost server: SIGKILL (liveliness gone) and SIGSTOP (heartbeats stop).

Runs a sim bridge and a server process (this script with `--role server`:
controller token + heartbeats + one APPROACH) as subprocesses, kills or
freezes the server while the robot drives, and measures the time from the
signal to the robot's HELD event (robot clock; one machine). Budget: 0.5 s.

Usage: .venv/bin/python bench/bench_hold_reaction.py [--trials 5]
"""

from __future__ import annotations

import argparse
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from policy.fact_schema import Otp  # noqa: E402
from policy.vocabulary import Primitive  # noqa: E402
from robot_bridge.client import RobotClient  # noqa: E402
from robot_bridge.link import LinkConfig, open_session  # noqa: E402
from robot_bridge.protocol import EventKind, HoldReason  # noqa: E402


def free_endpoint() -> str:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return f"tcp/127.0.0.1:{s.getsockname()[1]}"


def session_to(endpoint: str):
    return open_session(LinkConfig(connect=(endpoint,), listen=(free_endpoint(),)))


def run_server(endpoint: str) -> int:
    """The server role: attach, start APPROACH, say MOVING, idle until killed."""
    client = RobotClient(session_to(endpoint), "bench", server_id="bench-server")
    up = threading.Event()
    client.on_robot_liveliness(lambda alive: up.set() if alive else None)
    if not up.wait(30):
        return 1
    client.attach()
    time.sleep(0.2)
    ack = client.send_and_wait(Primitive.APPROACH, otp=Otp.MIDDLE, timeout=5)
    print("MOVING" if ack is not None and ack.accepted else f"REFUSED {ack}", flush=True)
    threading.Event().wait()
    return 0


def one_trial(sig: int, reason: HoldReason) -> float:
    endpoint = free_endpoint()
    bridge = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "server.cli",
            "bridge",
            "--backend",
            "sim",
            "--robot",
            "bench",
            "--listen",
            endpoint,
            "--log-level",
            "ERROR",
        ],
        cwd=REPO,
    )
    session = session_to(endpoint)
    watcher = RobotClient(session, "bench", server_id="bench-watcher")
    held: list = []
    got = threading.Event()

    def on_event(event) -> None:
        if event.kind is EventKind.HELD:
            held.append(event)
            got.set()

    watcher.on_event(on_event)
    first_state = threading.Event()
    watcher.on_state(lambda state: first_state.set())
    if not first_state.wait(30):  # the watcher must be linked to the robot before the trial starts
        raise RuntimeError("no robot state")
    server = subprocess.Popen(
        [sys.executable, __file__, "--role", "server", "--endpoint", endpoint],
        cwd=REPO,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        line = server.stdout.readline().strip()
        if line != "MOVING":
            raise RuntimeError(f"server role said {line!r}")
        time.sleep(1.0)  # robot under way
        if held:  # a heartbeat came late on a busy machine: the robot already held (safe, but no sample)
            print(
                f"spurious hold before the signal ({held[0].hold_reason.value}); trial skipped",
                file=sys.stderr,
            )
            return float("nan")
        signalled_at = time.time()
        os.kill(server.pid, sig)
        if not got.wait(5):
            raise RuntimeError(f"no HELD ({reason.value}) event")
        if held[0].hold_reason is not reason:
            raise RuntimeError(f"held for {held[0].hold_reason}, expected {reason.value}")
        return held[0].stamp - signalled_at
    finally:
        server.kill()
        server.wait()
        watcher.close()
        session.close()
        bridge.terminate()
        bridge.wait(timeout=10)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=5)
    parser.add_argument("--role", default="bench")
    parser.add_argument("--endpoint")
    args = parser.parse_args()
    if args.role == "server":
        return run_server(args.endpoint)
    for name, sig, reason in (
        ("sigkill", signal.SIGKILL, HoldReason.SERVER_LOST),
        ("sigstop", signal.SIGSTOP, HoldReason.HEARTBEAT_STALE),
    ):
        times = np.array([one_trial(sig, reason) for _ in range(args.trials)]) * 1000
        times = times[~np.isnan(times)]
        print(f"BENCH hold_after_server_{name}_trials {len(times)} trials")
        print(f"BENCH hold_after_server_{name}_median {np.median(times):.1f} ms")
        print(f"BENCH hold_after_server_{name}_max {times.max():.1f} ms")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Pose-frame latency robot -> server across two processes on loopback, and command round trips.

Starts a real bridge (`handover-console bridge --backend sim`) in a subprocess
publishing at 30 Hz, subscribes from this process, and measures receive time
minus the frame's robot stamp (one machine, one clock). For comparison it
replays the same arrivals through the published system's loop, which polled
the latest pose every 0.5 s. Then times command -> ack round trips.

With `--secure` both ends run the shipped secure configs (examples/zenoh-secure: mutual TLS,
user/password, access control on both ends) with throwaway test certificates, over tls/ on loopback.

Usage: .venv/bin/python bench/bench_pose_latency.py [--seconds 20] [--rate 30] [--commands 200] [--secure]
"""

from __future__ import annotations

import argparse
import math
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from policy.vocabulary import Control  # noqa: E402
from robot_bridge.client import RobotClient  # noqa: E402
from robot_bridge.link import LinkConfig, open_session  # noqa: E402

POLL_PERIOD_S = 0.5  # the published loop


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def percentiles(values_s: list[float]) -> tuple[float, float, float]:
    a = np.asarray(values_s) * 1000.0
    return float(np.percentile(a, 50)), float(np.percentile(a, 99)), float(a.max())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument("--rate", type=float, default=30.0)
    parser.add_argument("--commands", type=int, default=200)
    parser.add_argument("--secure", action="store_true", help="TLS + user/password + access control")
    args = parser.parse_args()

    scheme, bridge_config, server_config = "tcp", [], None
    if args.secure:
        import tempfile

        from robot_bridge.secure_setup import write_secure_link

        link = write_secure_link(Path(tempfile.mkdtemp(prefix="bench-secure-")), "bench")
        scheme, bridge_config, server_config = (
            "tls",
            ["--zenoh-config", str(link.robot_config)],
            link.server_config,
        )
    print(f"BENCH link {'tls + usrpwd + acl' if args.secure else 'tcp'}")
    robot_ep = f"{scheme}/127.0.0.1:{free_port()}"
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
            robot_ep,
            "--rate",
            str(args.rate),
            "--log-level",
            "WARNING",
            *bridge_config,
        ],
        cwd=REPO,
    )
    session = open_session(
        LinkConfig(
            connect=(robot_ep,), listen=(f"{scheme}/127.0.0.1:{free_port()}",), config_file=server_config
        )
    )
    client = RobotClient(session, "bench", server_id="bench-server")
    arrivals: list[tuple[float, float]] = []  # (received, robot stamp)
    lock = threading.Lock()
    alive = threading.Event()
    client.on_robot_liveliness(lambda up: alive.set() if up else None)

    def on_pose(frame) -> None:
        now = time.time()
        with lock:
            arrivals.append((now, frame.stamp))

    client.on_pose(on_pose)
    try:
        if not alive.wait(30):
            print("bridge did not come up", file=sys.stderr)
            return 1
        time.sleep(1.0)  # warm-up frames are dropped below
        with lock:
            arrivals.clear()
        time.sleep(args.seconds)
        with lock:
            samples = list(arrivals)
        latencies = [received - stamp for received, stamp in samples]
        p50, p99, worst = percentiles(latencies)
        print(f"BENCH pose_frames {len(samples)} frames")
        print(f"BENCH pose_rate {len(samples) / args.seconds:.1f} Hz")
        print(f"BENCH pose_latency_p50 {p50:.3f} ms")
        print(f"BENCH pose_latency_p99 {p99:.3f} ms")
        print(f"BENCH pose_latency_max {worst:.3f} ms")
        # The published loop read the latest pose at the next 0.5 s poll.
        polled = [math.ceil(received / POLL_PERIOD_S) * POLL_PERIOD_S - stamp for received, stamp in samples]
        p50, p99, _ = percentiles(polled)
        print(f"BENCH pose_latency_polled_500ms_p50 {p50:.1f} ms")
        print(f"BENCH pose_latency_polled_500ms_p99 {p99:.1f} ms")

        round_trips = []
        for i in range(args.commands):
            t0 = time.perf_counter()
            ack = client.send_and_wait(Control.HOLD, timeout=2.0)  # a no-op hold: always accepted
            if ack is None or not ack.accepted:
                print(f"command {i} not acknowledged: {ack}", file=sys.stderr)
                return 1
            round_trips.append(time.perf_counter() - t0)
        p50, p99, worst = percentiles(round_trips)
        print(f"BENCH command_ack_rtt_p50 {p50:.3f} ms")
        print(f"BENCH command_ack_rtt_p99 {p99:.3f} ms")
    finally:
        client.close()
        session.close()
        bridge.terminate()
        bridge.wait(timeout=10)
        if args.secure:
            import shutil

            shutil.rmtree(link.folder, ignore_errors=True)  # the TEST-ONLY keys
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

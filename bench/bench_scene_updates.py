"""The 3D view over an hour of data: cost per update and no growth of nodes, buffered messages or memory.

Applies `--steps` updates (default 36,000 = one hour at 10 Hz) of robot state,
pose and OTP estimate to a `LabScene` and flushes each (the flusher thread
would do this at <= 30 Hz), with one viser client connected through a real
WebSocket so messages are actually serialised and sent.

    .venv/bin/python bench/bench_scene_updates.py [--steps 36000]
"""

from __future__ import annotations

import argparse
import asyncio
import math
import resource
import sys
import threading
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from robot_bridge.lab import OTP_GOALS, TUCKED_GRIPPER  # noqa: E402
from server.scene import LabScene  # noqa: E402


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def state(i: int) -> dict:
    s = (math.sin(i / 80) + 1) / 2
    goal = np.array((*OTP_GOALS["LEFT"][0], *OTP_GOALS["LEFT"][1]))
    tucked = np.array((*TUCKED_GRIPPER, 0, 0, 0, 1))
    return {
        "robot_id": "bench",
        "base_x": -0.4 - 1.45 * s,
        "base_y": 3.2,
        "base_theta": -3.07,
        "gripper": tuple(tucked * (1 - s) + goal * s),
        "handover_goal": tuple(goal),
        "primitive": "REACH",
        "progress": s,
        "held": False,
    }


def drain_client(url: str, stop: threading.Event) -> None:
    """A viser client that reads (and drops) everything, as a browser tab would."""
    import websockets

    async def run() -> None:
        async with websockets.connect(
            url.replace("http", "ws"), subprotocols=["viser-v1.1.1"], max_size=None
        ) as ws:
            while not stop.is_set():
                try:
                    await asyncio.wait_for(ws.recv(), 0.2)
                except TimeoutError:
                    pass

    try:
        asyncio.run(run())
    except Exception as exc:  # the bench still measures the scene without a client
        print(f"note: viser client stopped: {exc}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=36_000)
    args = parser.parse_args()
    rng = np.random.default_rng(0)
    scene = LabScene(max_rate_hz=1000.0)
    stop = threading.Event()
    client = threading.Thread(target=drain_client, args=(scene.url, stop), daemon=True)
    client.start()
    time.sleep(1.0)
    buffer = scene.server._websock_server._broadcast_buffer.message_from_id
    times: list[float] = []
    marks: dict[str, tuple[int, int, float]] = {}
    try:
        for i in range(args.steps):
            pose = rng.uniform(-1, 1, (25, 4))
            pose[:, 3] = rng.uniform(0, 1, 25)
            p = rng.dirichlet([1, 1, 1])
            t0 = time.perf_counter()
            scene.update_robot(state(i))
            scene.update_participant(pose)
            scene.update_otp(
                dict(zip(("LEFT", "MIDDLE", "RIGHT"), p)), ("LEFT", "MIDDLE", "RIGHT")[int(np.argmax(p))]
            )
            scene.flush()
            times.append(time.perf_counter() - t0)
            if i in (999, args.steps - 1):
                marks["start" if i == 999 else "end"] = (scene.node_count(), len(buffer), rss_mb())
    finally:
        stop.set()
        scene.close()
    ms = np.array(times) * 1000
    (n0, b0, r0), (n1, b1, r1) = marks["start"], marks["end"]
    print(f"BENCH scene_update_p50 {np.percentile(ms, 50):.2f} ms (robot + pose + OTP, applied)")
    print(f"BENCH scene_update_p99 {np.percentile(ms, 99):.2f} ms")
    print(f"BENCH scene_updates_per_s {len(ms) / (ms.sum() / 1000):.0f} /s")
    print(f"BENCH scene_nodes_after_1k {n0} nodes")
    print(f"BENCH scene_nodes_after_{args.steps} {n1} nodes")
    print(f"BENCH scene_buffered_messages_after_1k {b0} messages")
    print(f"BENCH scene_buffered_messages_after_{args.steps} {b1} messages")
    print(f"BENCH scene_rss_after_1k {r0:.0f} MB")
    print(f"BENCH scene_rss_after_{args.steps} {r1:.0f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

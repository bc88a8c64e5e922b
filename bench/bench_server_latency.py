"""Pose frame published by a bridge process -> proposal (and prediction) on an operator WebSocket.

Real processes: `handover-console serve` (constant policy, so every decision point proposes), N sim
bridges at 30 Hz on loopback Zenoh, and this script as the browser: it rejects each proposal at once
so the next pose step proposes again. Latency = WebSocket receive time - the frame's robot stamp
(same machine, same clock). Prints BENCH lines; figures go in docs/BENCHMARKS.md ("## server").

    .venv/bin/python bench/bench_server_latency.py [--seconds 15] [--robots 1 8]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from tests.integration.server_rig import TOKENS, ServerProcess, SimBridge  # noqa: E402

WARMUP_S = 3.0  # first WebSocket messages, lazy imports, Zenoh routes settling


def rss_mb(pid: int) -> float:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


async def _operator(server, seconds: float) -> tuple[list, list, list]:
    """The operator's browser: asyncio (one thread, like a page's event loop); rejects every proposal."""
    from websockets.asyncio.client import connect

    proposals, predictions, in_server = [], [], []
    url = f"ws://127.0.0.1:{server.port}/ws?token={TOKENS['operator']}&client_id=bench"
    async with connect(url, origin=server.base, compression=None) as ws:
        start = time.time()
        warm = start + WARMUP_S
        while time.time() - start < seconds + WARMUP_S:
            try:
                text = await asyncio.wait_for(ws.recv(), 1.0)
            except TimeoutError:
                continue
            now = time.time()
            m = json.loads(text)
            if m["type"] == "snapshot":  # proposals made before we connected wait in the snapshot
                for robot in m["robots"]:
                    if robot["proposal"] and robot["proposal"]["status"] == "pending":
                        await ws.send(json.dumps({"type": "reject", "proposal_id": robot["proposal"]["id"]}))
            elif m["type"] == "proposal" and m["proposal"]["status"] == "pending":
                if now > warm:
                    proposals.append(now - m["proposal"]["frame_stamp"])
                    in_server.append(m["server_time"] - m["proposal"]["frame_stamp"])
                await ws.send(json.dumps({"type": "reject", "proposal_id": m["proposal"]["id"]}))
            elif m["type"] == "prediction" and now > warm:
                predictions.append(now - m["prediction"]["frame_stamp"])
    return proposals, predictions, in_server


def run(robots: int, seconds: float, policy: str) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        extra = {}
        if (
            policy == "eager"
        ):  # the real numpy runtime on an untrained bundle biased to "go": realistic compute
            from tests.learning.bundles import eager_bundle

            extra = {"policy": "bundle", "model_path": str(eager_bundle(Path(tmp) / "eager"))}
        else:
            extra = {"policy": policy}
        server = ServerProcess(Path(tmp), proposal_expiry_s=30.0, ws_state_hz=15.0, **extra)
        bridges = [SimBridge(f"bench{i}", server.zenoh_endpoint, 1.0, "--rate", "30") for i in range(robots)]
        try:
            for i in range(robots):
                server.wait_robot(f"bench{i}", timeout=90)  # 8 cold starts on a busy 2-core machine
            proposals, predictions, in_server = asyncio.run(_operator(server, seconds))
            rss = rss_mb(server.proc.pid)
        finally:
            for b in bridges:
                b.stop()
            server.stop()
    ms = lambda values: np.array(values) * 1000  # noqa: E731
    return {
        "proposals": ms(proposals),
        "predictions": ms(predictions),
        "proposals_sent": ms(in_server),
        "rss": rss,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--robots", type=int, nargs="+", default=[1, 8])
    parser.add_argument(
        "--policy",
        default="constant",
        choices=("constant", "eager", "bundle"),
        help="constant: always proposes; eager: the real runtime on an untrained go-biased bundle",
    )
    args = parser.parse_args()
    for n in args.robots:
        r = run(n, args.seconds, args.policy)
        print(f"# {n} robot(s), policy {args.policy}")
        labels = {
            "proposals": "frame_to_proposal",
            "predictions": "frame_to_prediction",
            "proposals_sent": "frame_to_proposal_sent_by_server",
        }  # the last: server_time stamp, no client lag
        for what, label in labels.items():
            values = r[what]
            if len(values) == 0:
                print(f"BENCH server_{label}_{n}robot_samples 0 count")
                continue
            print(f"BENCH server_{label}_{n}robot_p50 {np.percentile(values, 50):.2f} ms")
            print(f"BENCH server_{label}_{n}robot_p99 {np.percentile(values, 99):.2f} ms")
            print(f"BENCH server_{label}_{n}robot_samples {len(values)} count")
        print(f"BENCH server_rss_{n}robot {r['rss']:.0f} MB")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

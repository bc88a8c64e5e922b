"""Pose frame on ROS `/body_pose` -> prediction on the console, through the ROS backend + Zenoh; beside
the same figure with the sim backend.

Real processes: `roscore`, the fake Fetch (`robot_bridge.ros.fake_fetch --stamp-pose`, /body_pose at
15 Hz as `geometry_msgs/PoseArray`, keypoint 0's x = the wall time it was published),
`handover-console bridge --backend ros` at 30 Hz, `handover-console serve` (policy as chosen) and this
script as the operator's browser on `/ws` (rejects every proposal so the next step proposes again).
The ROS latency of a prediction = WebSocket receive time - the /body_pose publish time of the keypoints
it was computed from (read from the bridge's pose frames, matched by frame stamp); it includes the
bridge's sampling of the latest pose at its 30 Hz rate. The sim figure is receive time - frame stamp (the
sim renders its pose at the frame's time). One machine, one clock. Prints BENCH lines.

    .venv/bin/python bench/bench_ros_pose_latency.py [--seconds 15] [--policy eager] [--bridge-rate 30]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from robot_bridge.client import RobotClient  # noqa: E402
from robot_bridge.link import LinkConfig, open_session  # noqa: E402
from robot_bridge.ros.fake_fetch import STAMP_EPOCH  # noqa: E402
from tests.integration.bridge_rig import FAST_RETRY, endpoint, free_port  # noqa: E402
from tests.integration.ros_rig import FakeFetchProcess, RosMaster, write_test_config  # noqa: E402
from tests.integration.server_rig import TOKENS, ServerProcess, SimBridge, stop_process  # noqa: E402

WARMUP_S = 3.0


async def _predictions(server, seconds: float) -> list[tuple[float, float]]:
    """(receive time, frame stamp) of every prediction after the warm-up; rejects every proposal."""
    from websockets.asyncio.client import connect

    out = []
    url = f"ws://127.0.0.1:{server.port}/ws?token={TOKENS['operator']}&client_id=bench"
    async with connect(url, origin=server.base, compression=None) as ws:
        start = time.time()
        while time.time() - start < seconds + WARMUP_S:
            try:
                text = await asyncio.wait_for(ws.recv(), 1.0)
            except TimeoutError:
                continue
            now = time.time()
            m = json.loads(text)
            proposal = m.get("proposal") if m["type"] == "proposal" else None
            if proposal and proposal["status"] == "pending":
                await ws.send(json.dumps({"type": "reject", "proposal_id": proposal["id"]}))
            elif m["type"] == "prediction" and now > start + WARMUP_S:
                out.append((now, m["prediction"]["frame_stamp"]))
    return out


def _server(tmp: Path, policy: str) -> ServerProcess:
    extra = {"policy": policy}
    if policy == "eager":
        from tests.learning.bundles import eager_bundle

        extra = {"policy": "bundle", "model_path": str(eager_bundle(tmp / "eager"))}
    return ServerProcess(tmp, proposal_expiry_s=30.0, ws_state_hz=15.0, **extra)


def run_sim(seconds: float, policy: str) -> np.ndarray:
    with tempfile.TemporaryDirectory() as tmp:
        server = _server(Path(tmp), policy)
        bridge = SimBridge("benchsim", server.zenoh_endpoint, 1.0, "--rate", "30")
        try:
            server.wait_robot("benchsim", timeout=90)
            arrivals = asyncio.run(_predictions(server, seconds))
        finally:
            bridge.stop()
            server.stop()
    return np.array([recv - stamp for recv, stamp in arrivals]) * 1000


def run_ros(seconds: float, policy: str, rate: float = 30.0) -> np.ndarray:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        master = RosMaster(tmp / "ros_home")
        os.environ.update(
            {k: master.env[k] for k in ("ROS_MASTER_URI", "ROS_HOME", "ROS_LOG_DIR", "ROS_HOSTNAME")}
        )
        config = write_test_config(tmp, 'body_pose_type = "pose_array"\n')
        fake = FakeFetchProcess(master, config, "--stamp-pose", "--pose-rate", "15")
        server = _server(tmp, policy)
        listen = endpoint(free_port())
        cmd = [
            sys.executable,
            "-m",
            "server.cli",
            "bridge",
            "--backend",
            "ros",
            "--robot",
            "benchros",
            "--connect",
            server.zenoh_endpoint,
            "--listen",
            listen,
            "--rate",
            str(rate),
            "--ros-config",
            str(config),
            "--log-level",
            "WARNING",
        ]
        bridge = subprocess.Popen(cmd, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        session = open_session(
            LinkConfig(connect=(listen,), listen=(endpoint(free_port()),), extra=FAST_RETRY)
        )
        client = RobotClient(session, "benchros", server_id="bench-frames")
        published: dict[float, float] = {}  # frame stamp -> /body_pose publish time
        first_seen: dict[float, float] = {}  # /body_pose publish time -> first frame's arrival here
        lock = threading.Lock()

        def on_pose(frame) -> None:
            now = time.time()
            if frame.detected:
                sent = float(frame.keypoints[0, 0]) + STAMP_EPOCH
                with lock:
                    published[frame.stamp] = sent
                    first_seen.setdefault(sent, now)

        client.on_pose(on_pose)
        try:
            server.wait_robot("benchros", timeout=90)
            arrivals = asyncio.run(_predictions(server, seconds))
        finally:
            client.close()
            session.close()
            stop_process(bridge)
            server.stop()
            fake.stop()
            master.stop()
    with lock:
        matched = [recv - published[stamp] for recv, stamp in arrivals if stamp in published]
        legs = sorted(first_seen.items())[int(WARMUP_S * 15) :]
    if len(matched) < len(arrivals):
        print(f"# {len(arrivals) - len(matched)} predictions without a matching pose frame (dropped)")
    leg = np.array([seen - sent for sent, seen in legs]) * 1000
    print(f"BENCH ros_body_pose_to_zenoh_frame_p50 {np.percentile(leg, 50):.2f} ms")
    print(f"BENCH ros_body_pose_to_zenoh_frame_p99 {np.percentile(leg, 99):.2f} ms")
    print(f"BENCH ros_body_pose_to_zenoh_frame_samples {len(leg)} count")
    return np.array(matched) * 1000


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=15.0)
    parser.add_argument("--policy", default="eager", choices=("constant", "eager"))
    parser.add_argument("--bridge-rate", type=float, default=30.0, help="the ROS bridge's --rate (Hz)")
    parser.add_argument("--only-ros", action="store_true", help="skip the sim backend's run")
    args = parser.parse_args()
    runs = (("ros", lambda s, p: run_ros(s, p, args.bridge_rate)),)
    for name, run in runs if args.only_ros else (("sim", run_sim), *runs):
        values = run(args.seconds, args.policy)
        if len(values) == 0:
            print(f"BENCH {name}_pose_to_prediction_samples 0 count")
            continue
        print(f"BENCH {name}_pose_to_prediction_p50 {np.percentile(values, 50):.2f} ms")
        print(f"BENCH {name}_pose_to_prediction_p99 {np.percentile(values, 99):.2f} ms")
        print(f"BENCH {name}_pose_to_prediction_samples {len(values)} count")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

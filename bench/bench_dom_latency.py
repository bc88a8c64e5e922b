"""Proposal -> visible in the operator console's DOM, in real Chromium.

A scripted feed stands in for the server (same pages, same WebSocket message
models from server/api_models.py): it sends a snapshot, then telemetry at 15 Hz
(robot state, pose, prediction) and a new pending proposal every 100 ms. The
page timestamps each proposal when it is in the DOM and again at the next
animation frame (painted). Latency is measured from the proposal's `created_at`,
i.e. it includes serialising, the WebSocket, parsing and drawing, not the
server's own pose -> proposal time (bench/ of the server covers that).

    .venv/bin/python bench/bench_dom_latency.py [--proposals 300] [--with-scene]

`--with-scene` also embeds a live viser 3D view (software WebGL here), which
shares the machine's CPU with the console.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import socket
import sys
import threading
import time
import uuid
from pathlib import Path

import numpy as np
from fastapi import (
    FastAPI,
    WebSocket,
    WebSocketDisconnect,
)  # module level: FastAPI resolves the annotations here
from fastapi.staticfiles import StaticFiles

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from server.api_models import (  # noqa: E402
    ClassifierView,
    ConfigView,
    EstopView,
    LeaseView,
    PongMsg,
    PoseMsg,
    PredictionMsg,
    PredictionView,
    ProposalMsg,
    ProposalView,
    RobotStateMsg,
    RobotStateView,
    RobotView,
    SnapshotMsg,
)

ROBOT = "bench"
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def robot_state(seq: int, t: float) -> RobotStateView:
    now = time.time()
    return RobotStateView(
        seq=seq,
        stamp=now,
        received_at=now,
        t=t,
        episode=0,
        status="TO PARTICIPANT",
        arm_status="STATIONARY",
        base_status="STATIONARY",
        otp="MIDDLE",
        base_x=-1.85,
        base_y=3.2,
        base_theta=-3.07,
        gripper=[0.3, 0, 0.9, 0, 0, 0, 1],
        handover_goal=[0.85, 0, 0.9, 0, 0, 0, 1],
        primitive=None,
        progress=0.0,
        held=False,
        hold_reason=None,
        estopped=False,
    )


def proposal() -> ProposalView:
    now = time.time()
    return ProposalView(
        id=uuid.uuid4().hex,
        robot_id=ROBOT,
        session_id=None,
        decision_point="START_TRANSFER",
        primitive="REACH",
        otp="LEFT",
        confidence=0.9,
        probabilities={"transfer_start": [0.9, 0.1]},
        model_version="bench",
        mode="assist",
        created_at=now,
        expires_at=now + 60,
        execute_at=None,
        status="pending",
        resolved_at=None,
    )


def build_app(web_dir: Path, scene_url: str | None, tick_s: float, count: int, done: threading.Event):
    """The feed: telemetry every `tick_s`, a proposal every second tick, `count` proposals in all."""

    app = FastAPI()
    config = ConfigView(
        grace_period_s=2,
        proposal_expiry_s=60,
        max_prediction_age_s=0.5,
        vote_window_s=0.5,
        thresholds={},
        scene_url=scene_url,
        model_version="bench",
    )

    @app.websocket("/ws")
    async def ws(websocket: WebSocket, client_id: str = "bench-client") -> None:
        await websocket.accept()
        seq = 0

        async def send(message) -> None:
            nonlocal seq
            seq += 1
            await websocket.send_text(
                message.model_copy(update={"seq": seq, "server_time": time.time()}).model_dump_json()
            )

        robot = RobotView(
            robot_id=ROBOT,
            alive=True,
            mode="assist",
            lease=LeaseView(holder=client_id, since=time.time()),
            estop=EstopView(
                latched=False, robot_confirmed=False, requested_at=None, confirmed_at=None, by=None
            ),
            session_id=None,
            state=robot_state(0, 0.0),
            proposal=None,
            last_command=None,
        )
        await send(
            SnapshotMsg(
                role="operator",
                client_id=client_id,
                config=config,
                robots=[robot],
                sessions=[],
                episodes=[],
                annotations=[],
            )
        )

        async def pings() -> None:
            while True:
                text = await websocket.receive_text()
                if '"ping"' in text:
                    m = json.loads(text)
                    await send(PongMsg(id=m["id"], client_time=m["client_time"]))

        reader = asyncio.get_running_loop().create_task(pings())
        rng = np.random.default_rng(0)
        await asyncio.sleep(2.0)  # let the page settle (and the 3D view load)
        try:
            sent, tick, t0 = 0, 0, time.monotonic()
            while sent < count:
                tick += 1
                await send(RobotStateMsg(robot_id=ROBOT, state=robot_state(tick, tick * tick_s)))
                await send(
                    PoseMsg(
                        robot_id=ROBOT,
                        frame_seq=tick,
                        stamp=time.time(),
                        detected=True,
                        keypoints=rng.uniform(-1, 1, (25, 4)).round(4).tolist(),
                    )
                )
                await send(
                    PredictionMsg(
                        prediction=PredictionView(
                            robot_id=ROBOT,
                            decision_point="START_TRANSFER",
                            model_version="bench",
                            frame_seq=tick,
                            frame_stamp=time.time(),
                            otp_probabilities={"LEFT": 0.7, "MIDDLE": 0.2, "RIGHT": 0.1},
                            classifiers=[
                                ClassifierView(
                                    name="transfer_start",
                                    classes=["go", "wait"],
                                    probabilities=[0.9, 0.1],
                                    thresholds=[0.6, 0.4],
                                    decision="go",
                                )
                            ],
                        )
                    )
                )
                if tick % 2 == 0:
                    await send(ProposalMsg(proposal=proposal()))
                    sent += 1
                await asyncio.sleep(max(0.0, t0 + tick * tick_s - time.monotonic()))
            await asyncio.sleep(1.0)
            done.set()
            await asyncio.sleep(3600)
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            reader.cancel()

    app.mount("/", StaticFiles(directory=web_dir, html=True), name="web")
    return app


def percentiles(values: list[float]) -> tuple[float, float, float]:
    a = np.array(values)
    return float(np.percentile(a, 50)), float(np.percentile(a, 95)), float(np.percentile(a, 99))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--proposals", type=int, default=300)
    parser.add_argument("--period", type=float, default=0.1, help="seconds between proposals")
    parser.add_argument("--with-scene", action="store_true", help="embed a live viser 3D view too")
    parser.add_argument("--chromium", default="/usr/bin/chromium")
    args = parser.parse_args()

    import uvicorn
    from playwright.sync_api import sync_playwright

    scene = None
    if args.with_scene:
        from server.scene import LabScene

        scene = LabScene()
    done = threading.Event()
    port = free_port()
    app = build_app(REPO / "web", scene.url if scene else None, args.period / 2, args.proposals, done)
    server = uvicorn.Server(
        uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning", ws_ping_interval=None)
    )
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.02)
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=args.chromium, args=CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": 1600, "height": 1000})
            page.goto(f"http://127.0.0.1:{port}/?token=bench")
            if not done.wait(timeout=60 + args.proposals * args.period * 4):
                raise SystemExit("bench_dom_latency: error: the feed did not finish in time")
            records = page.evaluate("window.__console.proposalsShown.filter(r => r.painted_at)")
            browser.close()
    finally:
        server.should_exit = True
        thread.join(timeout=5)
        if scene is not None:
            scene.close()
    label = "with_scene" if args.with_scene else "no_scene"
    dom = [1000 * (r["shown_at"] - r["created_at"]) for r in records]
    paint = [1000 * (r["painted_at"] - r["created_at"]) for r in records]
    for name, values in (("dom", dom), ("paint", paint)):
        p50, p95, p99 = percentiles(values)
        print(f"BENCH proposal_to_{name}_{label}_p50 {p50:.1f} ms")
        print(f"BENCH proposal_to_{name}_{label}_p95 {p95:.1f} ms")
        print(f"BENCH proposal_to_{name}_{label}_p99 {p99:.1f} ms")
    print(f"BENCH proposal_to_dom_{label}_samples {len(records)} proposals")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

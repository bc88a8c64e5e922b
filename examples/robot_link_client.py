"""Talk to a robot bridge from Python: watch its state and pose, send a primitive, hold it, resume it.

Start a simulated robot, then run this against it:

    handover-console bridge --backend sim --robot fetch1 --listen tcp/127.0.0.1:7447
    .venv/bin/python examples/robot_link_client.py --connect tcp/127.0.0.1:7447 --robot fetch1

It attaches as a controller (liveliness token + heartbeats), so the robot may
move on its commands; when it exits, the robot holds whatever was moving.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from policy.fact_schema import Otp  # noqa: E402
from policy.vocabulary import Control, Primitive  # noqa: E402
from robot_bridge.client import RobotClient  # noqa: E402
from robot_bridge.link import LinkConfig, open_session  # noqa: E402
from robot_bridge.protocol import EventKind  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser(description="watch and command one robot over the Zenoh link")
    parser.add_argument("--connect", required=True, help="the bridge's endpoint, e.g. tcp/127.0.0.1:7447")
    parser.add_argument(
        "--listen", default="tcp/127.0.0.1:0", help="this peer's endpoint (default: any free port)"
    )
    parser.add_argument("--robot", default="fetch1")
    parser.add_argument("--zenoh-config", type=Path, help="Zenoh JSON5 file for a secured link")
    args = parser.parse_args()

    session = open_session(
        LinkConfig(connect=(args.connect,), listen=(args.listen,), config_file=args.zenoh_config)
    )
    client = RobotClient(session, args.robot, server_id="example-client")
    up = threading.Event()
    latest: dict = {}
    client.on_robot_liveliness(lambda alive: up.set() if alive else print("robot gone"))
    client.on_state(lambda state: latest.update(state=state))
    client.on_pose(lambda frame: latest.update(pose=frame))
    finished = threading.Event()  # the approach's DONE: wait on it, not on a guess of how long it takes

    def on_event(event) -> None:
        print(
            f"event  {event.kind.value:9} {event.primitive and event.primitive.value}"
            f" progress {event.progress:.2f} {event.hold_reason.value if event.hold_reason else ''}"
        )
        if event.kind is EventKind.DONE:
            finished.set()

    client.on_event(on_event)
    if not up.wait(10):
        print(f"no robot {args.robot!r} at {args.connect} (wrong endpoint, or credentials refused?)")
        return 1
    problem = client.verify()  # info answered, protocol version and robot id checked: before any command
    if problem is not None:
        print(f"not commanding robot {args.robot!r}: {problem}")
        return 1
    info = client.info
    print(
        f"robot  {info.robot_id}: {info.backend} backend, protocol v{info.protocol_version}, "
        f"{info.pose_rate_hz:.0f} Hz pose frames"
    )
    client.attach()

    def show(note: str) -> None:
        s, f = latest.get("state"), latest.get("pose")
        if s is not None:
            nose = f.keypoints[0, :3].round(2).tolist() if f is not None and f.detected else None
            print(
                f"state  {note:8} t={s.t:6.1f} {s.status and s.status.value:22} base_x={s.base_x:+.2f} "
                f"held={s.held} nose={nose}"
            )

    for action, otp, wait_s in (
        (Primitive.APPROACH, Otp.MIDDLE, 2.0),
        (Control.HOLD, None, 1.0),
        (Control.RESUME, None, None),  # None: until the approach is done (at most 30 s)
    ):
        ack = client.send_and_wait(action, otp=otp)
        print(
            f"ack    {action.value:9} accepted={ack.accepted if ack else None} {ack.detail if ack else 'no ack'}"
        )
        if wait_s is None:
            if not finished.wait(30):
                print("the approach did not finish within 30 s")
        else:
            time.sleep(wait_s)
        show(action.value)
    client.close()
    session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

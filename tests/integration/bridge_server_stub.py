"""A stand-in for the server process in the bridge safety tests (run as a subprocess).

It attaches to the robot as a controller (liveliness token + heartbeats), starts
one primitive, prints `MOVING` once the robot accepted it, then idles until it
is killed. Usage: python -m tests.integration.bridge_server_stub ENDPOINT ROBOT PRIMITIVE [OTP]
"""

from __future__ import annotations

import sys
import threading
import time

from policy.fact_schema import Otp
from policy.vocabulary import Primitive
from robot_bridge.client import RobotClient
from robot_bridge.link import LinkConfig, open_session
from tests.integration.bridge_rig import FAST_RETRY, endpoint, free_port


def main(argv: list[str]) -> int:
    connect, robot_id, primitive = argv[0], argv[1], Primitive(argv[2])
    otp = Otp(argv[3]) if len(argv) > 3 else None
    session = open_session(LinkConfig(connect=(connect,), listen=(endpoint(free_port()),), extra=FAST_RETRY))
    client = RobotClient(session, robot_id, server_id="stub-server")
    alive = threading.Event()
    client.on_robot_liveliness(lambda up: alive.set() if up else None)
    if not alive.wait(20):
        print("NO ROBOT", flush=True)
        return 1
    client.attach()
    time.sleep(0.2)  # let the robot see the controller token before it moves
    ack = client.send_and_wait(primitive, otp=otp, timeout=5)
    if ack is None or not ack.accepted:
        print(f"REFUSED {ack}", flush=True)
        return 1
    print("MOVING", flush=True)
    threading.Event().wait()  # until killed
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))

"""Cost of decoding the robot link's JSON messages: strict types (what the protocol does now) against the
lax parsing it did before (strings like "5" coerced), per message, on this process's CPU.

Usage: .venv/bin/python bench/bench_protocol_parse.py [--repeat 20000]
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from policy.vocabulary import Control  # noqa: E402
from robot_bridge import protocol as p  # noqa: E402


def per_message_us(adapter, payload: bytes, strict: bool, repeat: int) -> float:
    best = float("inf")
    for _ in range(5):  # best of five: the least disturbed by other processes
        t0 = time.process_time()
        for _ in range(repeat):
            adapter.validate_json(payload, strict=strict)
        best = min(best, (time.process_time() - t0) / repeat * 1e6)
    return best


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=20000)
    args = parser.parse_args()
    state = p.RobotState(
        robot_id="fetch1",
        seq=5120,
        stamp=1765616402.35,
        t=182.45,
        episode=3,
        status=None,
        arm_status=None,
        base_status=None,
        otp=None,
        base_linear=0.0,
        base_angular=0.0,
        arm_linear=0.0,
        base_x=-1.07,
        base_y=3.26,
        base_theta=-3.07,
        gripper=(0.3, 0.0, 0.9, 0.0, 0.0, 0.0, 1.0),
        handover_goal=(0.85, 0.35, 0.9, 0.0, 0.0, -0.2474, 0.9689),
        primitive=None,
        progress=0.0,
        held=False,
    )
    command = p.new_command(Control.HOLD, sender="lab-server-1", seq=1765616400000002, command_id="9b1e04c2")
    heartbeat = p.Heartbeat(sender="lab-server-1", seq=42, sent_at=1765616401.6, protocol_version=1)
    for name, adapter, message in (
        ("robot_state", p.ROBOT_TO_SERVER, state),
        ("control_command", p.SERVER_TO_ROBOT, command),
        ("heartbeat", p.SERVER_TO_ROBOT, heartbeat),
    ):
        payload = message.to_bytes()
        lax = per_message_us(adapter, payload, False, args.repeat)
        strict = per_message_us(adapter, payload, True, args.repeat)
        print(f"BENCH parse_{name}_lax_us {lax:.2f} us")
        print(f"BENCH parse_{name}_strict_us {strict:.2f} us")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

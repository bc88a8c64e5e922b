"""What every part of the wire shares: the protocol version, its key prefix, the timing limits, `ProtocolError`."""

from __future__ import annotations

PROTOCOL_VERSION = 1
PREFIX = f"handover/v{PROTOCOL_VERSION}"

# A command older than this (by its `issued_at`) is refused even if its own expiry is later.
MAX_COMMAND_AGE_S = 0.5
# Servers send a heartbeat this often.
HEARTBEAT_PERIOD_S = 0.1
# The robot holds a moving primitive if no command or heartbeat arrived for this long.
# 0.3 s (three missed beats), not 0.5 s: with detection at 0.3 s and a 20 ms safety
# tick the robot is held within 0.5 s of the server's last sign of life.
HEARTBEAT_TIMEOUT_S = 0.3
# A command stamped further than this in the robot's future means the clocks disagree.
MAX_CLOCK_SKEW_S = 1.0


class ProtocolError(ValueError):
    """A payload is not a valid message of this protocol; the text says what was wrong.

    `reason` is a short stable label of the problem (e.g. `seq: int_type`, `pose: size`), without the
    payload's values: receivers count and rate-limit their logs per (robot, reason).
    """

    def __init__(self, message: str, reason: str | None = None):
        super().__init__(message)
        self.reason = reason or message

"""Action primitives, decision points and the lab geometry shared by the bridge, simulator and server.

Figures are the published system's (see DESIGN.md): OTP goals in the base
frame and the nominal primitive durations.
"""

from __future__ import annotations

from enum import Enum

from policy.fact_schema import Otp


class Primitive(str, Enum):
    """The robot's action primitives (AP1-AP4 of the published policy)."""

    APPROACH = "APPROACH"  # AP1: drive from the storage desk to the participant
    REACH = "REACH"  # AP2: extend the arm to the object transfer position (OTP)
    RETRACT = "RETRACT"  # AP3: tuck, rotate, drive back to the storage desk, rotate back
    STORAGE_EXCHANGE = "STORAGE_EXCHANGE"  # AP4: exchange with the experimenter (not learned)


class Control(str, Enum):
    """Commands that act on the running primitive or the robot as a whole."""

    HOLD = "HOLD"
    RESUME = "RESUME"
    REVERSE = "REVERSE"
    ESTOP = "ESTOP"
    RESET = "RESET"  # clears a latched e-stop


class DecisionPoint(str, Enum):
    """Where the policy decides; each proposes one primitive."""

    START_EPISODE = "START_EPISODE"  # at storage: go to the participant? -> APPROACH (+ OTP)
    START_TRANSFER = "START_TRANSFER"  # at the participant: reach now? -> REACH (+ OTP)
    TRANSFER_COMPLETE = "TRANSFER_COMPLETE"  # holding at the OTP: done? -> RETRACT


PRIMITIVE_FOR_DECISION: dict[DecisionPoint, Primitive] = {
    DecisionPoint.START_EPISODE: Primitive.APPROACH,
    DecisionPoint.START_TRANSFER: Primitive.REACH,
    DecisionPoint.TRANSFER_COMPLETE: Primitive.RETRACT,
}

# Nominal durations of the published primitives, seconds.
NOMINAL_DURATION_S: dict[str, float] = {
    "approach": 5.5,
    "reach": 5.0,
    "tuck": 5.1,
    "return_leg": 27.5,  # tuck end -> rotate, drive back, exchange, rotate back
}

# End-effector goals in the base frame: position (x, y, z) and quaternion (qx, qy, qz, qw).
OTP_GOALS: dict[Otp, tuple[tuple[float, float, float], tuple[float, float, float, float]]] = {
    Otp.MIDDLE: ((0.85, 0.0, 0.9), (0.0, 0.0, 0.0, 1.0)),
    Otp.LEFT: ((0.85, 0.35, 0.9), (0.0, 0.0, -0.2474, 0.9689)),
    Otp.RIGHT: ((0.85, -0.35, 0.9), (0.0, 0.0, -0.2474, 0.9689)),
}
TUCKED_GRIPPER = (0.30, 0.0, 0.90)

# Lab layout in the map frame (from the published logs).
HEADING_TO_PARTICIPANT = -3.07  # rad
HEADING_TO_STORAGE = 0.15  # rad
BASE_MAX_SPEED = 1.0  # m/s

"""The lab geometry shared by the bridge, simulator and server: OTP goals, the tucked gripper, headings.

Figures are the published system's (see DESIGN.md): OTP goals in the base
frame and the nominal primitive durations. The primitives, controls and
decision points themselves are `policy.vocabulary`'s (the bottom of the import
graph).
"""

from __future__ import annotations

from policy.fact_schema import Otp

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

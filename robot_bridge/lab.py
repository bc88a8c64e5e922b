"""The two-desk lab of the FACT dataset, defined once for the bridge, the backends, the simulator and the 3D view:
the published system's figures (OTP goals in the base frame, the tucked gripper, the headings, nominal primitive
durations; see DESIGN.md), a gripper pose's layout (`Pose7`, as on the wire in `RobotState.gripper`) and where the
desks are (`LabLayout`). The primitives, controls and decision points themselves are `policy.vocabulary`'s.
"""

from __future__ import annotations

from dataclasses import dataclass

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

Pose7 = tuple[float, float, float, float, float, float, float]  # x, y, z, qx, qy, qz, qw


@dataclass(frozen=True)
class LabLayout:
    """The desks in the map frame: the robot's stops at the storage desk and at the participant's work desk
    (both at `y`, on the map's x axis), and the desks and seat measured from the stops.

    The simulator samples one per session (`robot_bridge.sim.world.sample_lab`); the 3D view draws the nominal
    one (the defaults).
    """

    storage_x: float = -0.40
    participant_x: float = -1.85
    y: float = 3.20
    speed_factor: float = 1.0  # the simulator: >1 = this session's primitives run a little slower
    desk_distance: float = 1.05  # robot stop -> desk centre, along the heading
    seat_distance: float = 1.75  # robot stop at the work desk -> the participant's seat
    desk_size: tuple[float, float, float] = (0.7, 1.3, 0.74)  # depth, width, height

    @property
    def distance(self) -> float:
        """How far the base drives between the two stops."""
        return abs(self.storage_x - self.participant_x)

    @property
    def work_stop(self) -> tuple[float, float, float]:
        """Where the robot stops at the participant: x, y, heading (map frame)."""
        return (self.participant_x, self.y, HEADING_TO_PARTICIPANT)

    @property
    def storage_stop(self) -> tuple[float, float, float]:
        """Where the robot stops at the storage desk: x, y, heading (map frame)."""
        return (self.storage_x, self.y, HEADING_TO_STORAGE)

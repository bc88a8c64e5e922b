"""The two-desk lab of the FACT dataset: a gripper pose's layout (`Pose7`) and where the desks are (`LabLayout`).

One definition for the wire (`RobotState.gripper`), the backends, the simulator and the 3D view.
"""

from __future__ import annotations

from dataclasses import dataclass

from robot_bridge.primitives import HEADING_TO_PARTICIPANT, HEADING_TO_STORAGE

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

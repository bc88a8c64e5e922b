"""`SimBackend`: the simulated Fetch, participant and experimenter (this package) as the bridge's backend.

A thin adapter: the world does the kinematics and the people; this class maps
its refusals to `BackendRefusal` and its snapshot to `BackendState`. The e-stop
latch lives in the bridge's runtime, which refuses every command until RESET.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from policy.fact_schema import Otp
from policy.vocabulary import Primitive
from robot_bridge.backend import BackendRefusal, BackendState, RobotBackend
from robot_bridge.sim.participant import ParticipantProfile
from robot_bridge.sim.world import SimRefusal, SimWorld

MAX_SUBSTEP_S = 0.05  # large steps (fast-forward) are split so the kinematics stay smooth


class SimBackend(RobotBackend):
    name = "sim"

    def __init__(self, world: SimWorld):
        self.world = world

    @classmethod
    def create(cls, seed: int = 0, participant: int = 0) -> SimBackend:
        profile = ParticipantProfile.sample(np.random.default_rng(seed), participant)
        return cls(SimWorld(profile, seed))

    def _call(self, action: Callable[[], object]) -> None:
        try:
            action()
        except SimRefusal as exc:
            raise BackendRefusal(str(getattr(exc, "reason", exc))) from None

    def execute(self, primitive: Primitive, otp: Otp | None) -> None:
        self._call(lambda: self.world.start_primitive(primitive, otp))

    def hold(self) -> None:
        self._call(self.world.hold)

    def resume(self) -> None:
        self._call(self.world.resume)

    def reverse(self) -> None:
        self._call(self.world.reverse)

    def stop(self) -> None:
        self.world.stop()

    def reset(self) -> None:
        self.world.reset()

    def step(self, dt: float) -> None:
        while dt > 1e-9:
            chunk = min(dt, MAX_SUBSTEP_S)
            self.world.step(chunk)
            dt -= chunk

    def state(self) -> BackendState:
        return self.world.robot()

    def camera_source(self, lock):
        """The simulated head and room cameras (robot_bridge/camera.py), drawn from the world under `lock`."""
        from robot_bridge.camera import SimCameras

        return SimCameras(self.world, lock=lock).frames

    def pose(self) -> np.ndarray | None:
        keypoints = np.asarray(self.world.pose(), dtype=np.float64)
        return None if not keypoints.any() else keypoints

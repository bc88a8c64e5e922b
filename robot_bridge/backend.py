"""`RobotBackend`: what the bridge needs from a robot (simulated, replayed or real).

The bridge owns the wire and the safety rules; a backend only moves (or pretends
to move) the robot. Calls come from one thread at a time (the bridge serialises
them), so a backend need not be thread-safe. See docs/ROBOTS.md for how each
call maps to a ROS Fetch.
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field, replace

import numpy as np

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.vocabulary import Control, Primitive
from robot_bridge.lab import OTP_GOALS, TUCKED_GRIPPER, Pose7


class BackendRefusal(Exception):
    """The backend cannot do what was asked now (wrong phase, unsupported); `reason` says why."""

    def __init__(self, reason: str, unsupported: bool = False):
        super().__init__(reason)
        self.reason = reason
        self.unsupported = unsupported  # True: this backend never can (not just "not now")


@dataclass(frozen=True)
class BackendState:
    """The robot as a backend reports it: the FACT robot columns plus the running primitive."""

    t: float = 0.0
    episode: int = 0
    status: Status | None = None
    arm_status: ArmStatus | None = ArmStatus.STATIONARY
    base_status: BaseStatus | None = BaseStatus.STATIONARY
    otp: Otp | None = None
    base_linear: float = 0.0
    base_angular: float = 0.0
    arm_linear: float = 0.0
    base_x: float = 0.0
    base_y: float = 0.0
    base_theta: float = 0.0
    gripper: Pose7 = (*TUCKED_GRIPPER, 0.0, 0.0, 0.0, 1.0)
    handover_goal: Pose7 = (*OTP_GOALS[Otp.MIDDLE][0], *OTP_GOALS[Otp.MIDDLE][1])
    primitive: Primitive | None = None
    progress: float = 0.0
    held: bool = False

    @property
    def moving(self) -> bool:
        """A primitive is running and not held: what the heartbeat watchdog protects."""
        return self.primitive is not None and not self.held


class RobotBackend(abc.ABC):
    """A robot the bridge can drive. Raise `BackendRefusal` for a command that cannot run now."""

    name: str = "backend"
    primitives: tuple[Primitive, ...] = tuple(Primitive)
    controls: tuple[Control, ...] = tuple(Control)
    # A recording must arrive complete (every row once); a live robot's stale frame is better dropped.
    lossless_stream: bool = False

    @abc.abstractmethod
    def execute(self, primitive: Primitive, otp: Otp | None) -> None:
        """Start `primitive` (APPROACH and REACH take an OTP); returns at once, motion runs in `step`."""

    @abc.abstractmethod
    def hold(self) -> None:
        """Freeze the running primitive where it is (resumable). No-op when nothing runs."""

    @abc.abstractmethod
    def resume(self) -> None:
        """Continue a held primitive."""

    @abc.abstractmethod
    def reverse(self) -> None:
        """Run the current primitive backwards toward its start."""

    @abc.abstractmethod
    def stop(self) -> None:
        """Emergency stop: all motion ends now. The bridge latches it until `reset`."""

    @abc.abstractmethod
    def reset(self) -> None:
        """Clear the e-stop; the robot stays where it is, nothing resumes by itself."""

    @abc.abstractmethod
    def step(self, dt: float) -> None:
        """Advance the backend by `dt` seconds of wall time."""

    @abc.abstractmethod
    def state(self) -> BackendState:
        """The robot now."""

    @abc.abstractmethod
    def pose(self) -> np.ndarray | None:
        """Latest participant keypoints (25, 4) float64, or None when nobody is detected."""

    def samples(self) -> list[tuple[BackendState, np.ndarray | None]]:
        """What to publish now: (state, keypoints) pairs, oldest first. A live robot reports its present;
        a recording overrides this to report every recorded step since the last call."""
        return [(self.state(), self.pose())]

    def close(self) -> None:  # noqa: B027 (optional hook, not abstract)
        """Release hardware or files; the default has nothing to release."""


@dataclass
class FakeBackend(RobotBackend):
    """A scripted robot for unit tests: each primitive runs `duration_s`, calls are recorded."""

    duration_s: float = 1.0
    refuse: dict[Primitive, str] = field(default_factory=dict)
    calls: list[str] = field(default_factory=list)
    name: str = "fake"

    def __post_init__(self) -> None:
        self._state = BackendState()
        self._direction = 1.0
        self._stopped = False

    def execute(self, primitive: Primitive, otp: Otp | None) -> None:
        if primitive in self.refuse:
            raise BackendRefusal(self.refuse[primitive])
        self.calls.append(f"execute {primitive.value} {otp.value if otp else '-'}")
        self._direction = 1.0
        self._state = replace(
            self._state, primitive=primitive, otp=otp or self._state.otp, progress=0.0, held=False
        )

    def hold(self) -> None:
        self.calls.append("hold")
        self._state = replace(self._state, held=self._state.primitive is not None)

    def resume(self) -> None:
        self.calls.append("resume")
        self._state = replace(self._state, held=False)

    def reverse(self) -> None:
        self.calls.append("reverse")
        self._direction = -self._direction

    def stop(self) -> None:
        self.calls.append("stop")
        self._stopped = True
        self._state = replace(self._state, primitive=None, held=False)

    def reset(self) -> None:
        self.calls.append("reset")
        self._stopped = False

    def step(self, dt: float) -> None:
        s = self._state
        t = s.t + dt
        if s.moving:
            progress = min(1.0, max(0.0, s.progress + self._direction * dt / self.duration_s))
            finished = progress >= 1.0 or (self._direction < 0 and progress <= 0.0)
            s = replace(s, progress=progress, primitive=None if finished else s.primitive)
        self._state = replace(s, t=t)

    def state(self) -> BackendState:
        return self._state

    def pose(self) -> np.ndarray | None:
        kp = np.zeros((25, 4))
        kp[:, 3] = 1.0
        kp[0, 0] = self._state.t  # lets tests see frames advance
        return kp

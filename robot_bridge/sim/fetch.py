"""A kinematic Fetch in the two-desk lab of the FACT dataset.

The base drives along the map's x axis between the storage desk (x near 0,
heading 0.15 rad toward it) and the participant's work desk (about 1.5 m
further toward -x, heading -3.07 rad), rotating in place between. The arm moves
between the tucked gripper pose and the three OTP goals. Every primitive is a
list of timed segments with smooth velocity profiles, so it can be held,
resumed or reversed anywhere. Durations are near the published ones (approach
5.5 s, reach 5.0 s, tuck 5.1 s, return leg ~27.5 s).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import Enum

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.vocabulary import Primitive
from robot_bridge.lab import (
    BASE_MAX_SPEED,
    HEADING_TO_PARTICIPANT,
    HEADING_TO_STORAGE,
    NOMINAL_DURATION_S,
    OTP_GOALS,
    TUCKED_GRIPPER,
    LabLayout,
    Pose7,
)

TUCKED_POSE: Pose7 = (*TUCKED_GRIPPER, 0.0, 0.0, 0.0, 1.0)
EXPERIMENTER_GOAL: Pose7 = (0.75, 0.0, 0.95, 0.0, 0.0, 0.0, 1.0)  # where the experimenter takes/loads objects
BASE_MAX_ANGULAR = 1.0  # rad/s, for normalising the angular control input
ARM_MAX_SPEED = 0.25  # m/s, for normalising the arm control input
_ACCEL_FRACTION = 0.25  # share of a drive/rotation spent accelerating (and decelerating)


def otp_pose(otp: Otp) -> Pose7:
    position, quaternion = OTP_GOALS[otp]
    return (*position, *quaternion)


class Phase(str, Enum):
    """Where the robot is between primitives; decides which primitive may start."""

    AT_STORAGE = "AT_STORAGE"  # facing the participant, arm tucked: APPROACH may start
    AT_PARTICIPANT = "AT_PARTICIPANT"  # arm tucked: REACH (or RETRACT without a transfer)
    EXTENDED = "EXTENDED"  # arm at the OTP: RETRACT
    AT_STORAGE_DESK = "AT_STORAGE_DESK"  # facing the storage desk: STORAGE_EXCHANGE
    MOVING = "MOVING"  # a primitive is running (or held, or reversing)


PHASE_AFTER = {
    Primitive.APPROACH: Phase.AT_PARTICIPANT,
    Primitive.REACH: Phase.EXTENDED,
    Primitive.RETRACT: Phase.AT_STORAGE_DESK,
    Primitive.STORAGE_EXCHANGE: Phase.AT_STORAGE,
}


def _trapezoid(u: float) -> tuple[float, float]:
    """Normalised position and velocity (d/du) of a trapezoidal velocity profile."""
    f = _ACCEL_FRACTION
    peak = 1.0 / (1.0 - f)
    if u < f:
        return peak * u * u / (2 * f), peak * u / f
    if u <= 1.0 - f:
        return peak * (u - f / 2), peak
    w = 1.0 - u
    return 1.0 - peak * w * w / (2 * f), peak * w / f


def _min_jerk(u: float) -> tuple[float, float]:
    return u**3 * (10 - 15 * u + 6 * u * u), 30 * u * u * (1 - u) ** 2


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


@dataclass
class Segment:
    """One smooth motion: the base from one pose to another, or the gripper, or a wait."""

    name: str
    duration: float
    status: Status
    base_status: BaseStatus
    arm_status: ArmStatus
    base_from: tuple[float, float, float]
    base_to: tuple[float, float, float]
    grip_from: Pose7
    grip_to: Pose7

    def at(self, elapsed: float) -> tuple[tuple[float, float, float], Pose7, float, float, float]:
        """Base pose, gripper pose and (linear, angular, arm) speeds `elapsed` s into the segment."""
        u = min(max(elapsed / self.duration, 0.0), 1.0) if self.duration > 0 else 1.0
        moving_base = self.base_from != self.base_to
        s, ds = _trapezoid(u) if moving_base else _min_jerk(u)
        bx0, by0, bt0 = self.base_from
        bx1, by1, bt1 = self.base_to
        dtheta = _wrap(bt1 - bt0)
        base = (bx0 + (bx1 - bx0) * s, by0 + (by1 - by0) * s, _wrap(bt0 + dtheta * s))
        grip = tuple(a + (b - a) * s for a, b in zip(self.grip_from, self.grip_to))
        norm = math.sqrt(sum(q * q for q in grip[3:])) or 1.0
        grip = (*grip[:3], *(q / norm for q in grip[3:]))
        rate = ds / self.duration if self.duration > 0 else 0.0
        linear = math.hypot(bx1 - bx0, by1 - by0) * rate
        angular = dtheta * rate
        arm = math.dist(self.grip_from[:3], self.grip_to[:3]) * rate
        return base, grip, linear, angular, arm  # type: ignore[return-value]


@dataclass
class RunningPrimitive:
    primitive: Primitive
    segments: list[Segment]
    phase_before: Phase
    status_before: Status
    index: int = 0
    elapsed: float = 0.0  # within the current segment
    direction: float = 1.0  # +1 forward, -1 reversing toward the start
    held: bool = False

    @property
    def total(self) -> float:
        return sum(seg.duration for seg in self.segments)

    @property
    def progress(self) -> float:
        done = sum(seg.duration for seg in self.segments[: self.index]) + self.elapsed
        return min(max(done / self.total, 0.0), 1.0) if self.total > 0 else 1.0


@dataclass
class FetchEvent:
    """Something the world and the participant react to."""

    kind: str  # "done" | "cancelled" | "segment_done"
    primitive: Primitive
    segment: str = ""


@dataclass
class KinematicFetch:
    """Base and arm state plus the running primitive; `step` advances the motion."""

    lab: LabLayout = field(default_factory=LabLayout)
    phase: Phase = Phase.AT_STORAGE
    base: tuple[float, float, float] = (0.0, 0.0, HEADING_TO_PARTICIPANT)
    gripper: Pose7 = TUCKED_POSE
    idle_status: Status = Status.ROTATE_TO_PARTICIPANT
    running: RunningPrimitive | None = None
    speeds: tuple[float, float, float] = (0.0, 0.0, 0.0)  # base linear (signed), angular, arm (signed)

    def __post_init__(self) -> None:
        if self.base == (0.0, 0.0, HEADING_TO_PARTICIPANT):
            self.base = (self.lab.storage_x, self.lab.y, HEADING_TO_PARTICIPANT)

    # ------------------------------------------------------------ building primitives

    def _seg(
        self,
        name: str,
        duration: float,
        status: Status,
        base_status: BaseStatus,
        arm_status: ArmStatus,
        base_to: tuple[float, float, float] | None = None,
        grip_to: Pose7 | None = None,
        base_from: tuple[float, float, float] | None = None,
        grip_from: Pose7 | None = None,
    ) -> Segment:
        b0 = base_from or self.base
        g0 = grip_from or self.gripper
        return Segment(
            name,
            duration * self.lab.speed_factor,
            status,
            base_status,
            arm_status,
            b0,
            base_to or b0,
            g0,
            grip_to or g0,
        )

    def build(self, primitive: Primitive, otp: Otp, exchange_s: float | None) -> list[Segment]:
        """Segments of `primitive` from the current pose. `exchange_s`: experimenter time (None = skip)."""
        lab = self.lab
        at_participant = (lab.participant_x, lab.y, HEADING_TO_PARTICIPANT)
        facing_storage = (lab.participant_x, lab.y, HEADING_TO_STORAGE)
        at_desk = (lab.storage_x, lab.y, HEADING_TO_STORAGE)
        ready = (lab.storage_x, lab.y, HEADING_TO_PARTICIPANT)
        approach_s = NOMINAL_DURATION_S["approach"] * lab.distance / 1.45
        rotate_s = 4.6
        if primitive is Primitive.APPROACH:
            return [
                self._seg(
                    "drive",
                    approach_s,
                    Status.TO_PARTICIPANT,
                    BaseStatus.TO_PARTICIPANT,
                    ArmStatus.STATIONARY,
                    base_to=at_participant,
                )
            ]
        if primitive is Primitive.REACH:
            goal = otp_pose(otp)
            reach_s = NOMINAL_DURATION_S["reach"] * (math.dist(self.gripper[:3], goal[:3]) / 0.55) ** 0.15
            return [
                self._seg(
                    "reach",
                    reach_s,
                    Status.PARTICIPANT_HANDOVER,
                    BaseStatus.STATIONARY,
                    ArmStatus.REACHING,
                    grip_to=goal,
                )
            ]
        if primitive is Primitive.RETRACT:
            segments = []
            if self.gripper != TUCKED_POSE:
                segments.append(
                    self._seg(
                        "tuck",
                        NOMINAL_DURATION_S["tuck"],
                        Status.PARTICIPANT_HANDOVER,
                        BaseStatus.STATIONARY,
                        ArmStatus.TUCKING,
                        grip_to=TUCKED_POSE,
                    )
                )
            segments.append(
                self._seg(
                    "rotate",
                    rotate_s,
                    Status.ROTATE_TO_OPERATOR,
                    BaseStatus.ROTATING,
                    ArmStatus.STATIONARY,
                    base_from=self.base,
                    base_to=facing_storage,
                    grip_from=TUCKED_POSE,
                )
            )
            segments.append(
                self._seg(
                    "drive",
                    approach_s,
                    Status.TO_OPERATOR,
                    BaseStatus.TO_OPERATOR,
                    ArmStatus.STATIONARY,
                    base_from=facing_storage,
                    base_to=at_desk,
                    grip_from=TUCKED_POSE,
                )
            )
            return segments
        # STORAGE_EXCHANGE: optional operator handover, then rotate back toward the participant.
        segments = []
        if exchange_s is not None:
            segments += [
                self._seg(
                    "exchange_reach",
                    3.5,
                    Status.OPERATOR_HANDOVER,
                    BaseStatus.STATIONARY,
                    ArmStatus.REACHING,
                    grip_to=EXPERIMENTER_GOAL,
                ),
                self._seg(
                    "exchange",
                    exchange_s,
                    Status.OPERATOR_HANDOVER,
                    BaseStatus.STATIONARY,
                    ArmStatus.STATIONARY,
                    grip_from=EXPERIMENTER_GOAL,
                ),
                self._seg(
                    "exchange_tuck",
                    3.5,
                    Status.OPERATOR_HANDOVER,
                    BaseStatus.STATIONARY,
                    ArmStatus.TUCKING,
                    grip_from=EXPERIMENTER_GOAL,
                    grip_to=TUCKED_POSE,
                ),
            ]
        segments.append(
            self._seg(
                "rotate",
                rotate_s,
                Status.ROTATE_TO_PARTICIPANT,
                BaseStatus.ROTATING,
                ArmStatus.STATIONARY,
                base_from=self.base,
                base_to=ready,
                grip_from=TUCKED_POSE,
            )
        )
        return segments

    def start(self, primitive: Primitive, segments: list[Segment]) -> None:
        self.running = RunningPrimitive(primitive, segments, self.phase, self.idle_status)
        self.phase = Phase.MOVING

    # ------------------------------------------------------------ motion

    @property
    def current(self) -> Segment | None:
        run = self.running
        return run.segments[run.index] if run else None

    def step(self, dt: float) -> list[FetchEvent]:
        run = self.running
        if run is None or run.held:
            self.speeds = (0.0, 0.0, 0.0)
            return []
        events: list[FetchEvent] = []
        remaining = dt
        while remaining > 1e-12 and self.running is not None:
            seg = run.segments[run.index]
            if run.direction > 0:
                used = min(remaining, seg.duration - run.elapsed)
                run.elapsed += used
                remaining -= used
                if run.elapsed >= seg.duration - 1e-9:
                    self._apply(seg, seg.duration)
                    events.append(FetchEvent("segment_done", run.primitive, seg.name))
                    if run.index + 1 == len(run.segments):
                        self._finish(PHASE_AFTER[run.primitive], seg.status)
                        events.append(FetchEvent("done", run.primitive))
                        break
                    run.index += 1
                    run.elapsed = 0.0
                    continue
            else:
                used = min(remaining, run.elapsed)
                run.elapsed -= used
                remaining -= used
                if run.elapsed <= 1e-9:
                    self._apply(seg, 0.0)
                    if run.index == 0:
                        self._finish(run.phase_before, run.status_before)
                        events.append(FetchEvent("cancelled", run.primitive))
                        break
                    run.index -= 1
                    run.elapsed = run.segments[run.index].duration
                    continue
            self._apply(seg, run.elapsed)
        return events

    def _apply(self, seg: Segment, elapsed: float) -> None:
        base, grip, linear, angular, arm = seg.at(elapsed)
        sign = self.running.direction if self.running else 1.0
        self.base, self.gripper = base, grip
        self.speeds = (sign * linear, sign * angular, sign * arm)

    def _finish(self, phase: Phase, idle_status: Status) -> None:
        self.running = None
        self.phase = phase
        self.idle_status = idle_status
        self.speeds = (0.0, 0.0, 0.0)

    # ------------------------------------------------------------ what the FACT columns show

    def statuses(self) -> tuple[Status, BaseStatus, ArmStatus]:
        run = self.running
        if run is None or run.held:
            status = self.current.status if run else self.idle_status
            return status, BaseStatus.STATIONARY, ArmStatus.STATIONARY
        seg = run.segments[run.index]
        if run.direction > 0:
            return seg.status, seg.base_status, seg.arm_status
        base = {
            BaseStatus.TO_PARTICIPANT: BaseStatus.TO_OPERATOR,
            BaseStatus.TO_OPERATOR: BaseStatus.TO_PARTICIPANT,
        }
        arm = {ArmStatus.REACHING: ArmStatus.TUCKING, ArmStatus.TUCKING: ArmStatus.REACHING}
        return seg.status, base.get(seg.base_status, seg.base_status), arm.get(seg.arm_status, seg.arm_status)

    def control_inputs(self) -> tuple[float, float, float]:
        """Joystick-like inputs in [-1, 1]: base linear, base angular, arm linear."""
        linear, angular, arm = self.speeds
        clip = lambda v: max(-1.0, min(1.0, v))  # noqa: E731
        return clip(linear / BASE_MAX_SPEED), clip(angular / BASE_MAX_ANGULAR), clip(arm / ARM_MAX_SPEED)

    @property
    def approach_fraction(self) -> float:
        """0 at the storage desk .. 1 at the participant."""
        lab = self.lab
        return min(max((self.base[0] - lab.storage_x) / (lab.participant_x - lab.storage_x), 0.0), 1.0)

    @property
    def arm_extension(self) -> float:
        """0 tucked .. 1 at an OTP goal (distance along x)."""
        return min(max((self.gripper[0] - TUCKED_GRIPPER[0]) / (0.85 - TUCKED_GRIPPER[0]), 0.0), 1.0)

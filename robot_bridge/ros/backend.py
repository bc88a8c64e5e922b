"""`RosBackend`: the four primitives on a Fetch's ROS interfaces, through the rospy adapter process.

The backend plans each primitive as segments (rotate the base to a heading, drive to a point, move the
arm to a named joint configuration, wait) and runs each with a saturated proportional controller on
what ROS reports (tf map->base_link, tf base_link->gripper_link, /joint_states): base velocity as a
Twist, arm joint velocities as a JointJog. HOLD publishes zero velocity at once and keeps doing so;
RESUME re-issues the segment from where the robot is; REVERSE runs the segments done so far back to
their starts. The safety rules (heartbeat, expiry, e-stop latch) stay in the bridge's `RobotRuntime`.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.vocabulary import Primitive
from robot_bridge.backend import BackendRefusal, BackendState, RobotBackend
from robot_bridge.lab import BASE_MAX_SPEED, OTP_GOALS, TUCKED_GRIPPER
from robot_bridge.ros.config import RosConfig
from robot_bridge.sim.fetch import BASE_MAX_ANGULAR, PHASE_AFTER, Phase

POSE_STALE_S = 1.0  # no /body_pose for this long: nobody is detected
OBSERVATION_STALE_S = 0.3  # no robot report from the adapter for this long: halt the running segment
_NEEDS = {  # primitive: (phases it may start in, what to tell the operator otherwise)
    Primitive.APPROACH: ((Phase.AT_STORAGE,), "at the storage desk facing the participant"),
    Primitive.REACH: ((Phase.AT_PARTICIPANT,), "at the participant with the arm tucked"),
    Primitive.RETRACT: ((Phase.AT_PARTICIPANT, Phase.EXTENDED), "at the participant"),
    Primitive.STORAGE_EXCHANGE: ((Phase.AT_STORAGE_DESK,), "at the storage desk after a retract"),
}
_BACKWARD_BASE = {
    BaseStatus.TO_PARTICIPANT: BaseStatus.TO_OPERATOR,
    BaseStatus.TO_OPERATOR: BaseStatus.TO_PARTICIPANT,
}
_BACKWARD_ARM = {ArmStatus.REACHING: ArmStatus.TUCKING, ArmStatus.TUCKING: ArmStatus.REACHING}


def _wrap(angle: float) -> float:
    return math.atan2(math.sin(angle), math.cos(angle))


def _along_x(yaw: float) -> float:
    """cos(yaw), kept away from 0: a drive is only planned after rotating to face along map x."""
    c = math.cos(yaw)
    return c if abs(c) >= 0.3 else math.copysign(0.3, c)


def _clip(value: float, limit: float) -> float:
    return max(-limit, min(limit, value))


@dataclass
class Segment:
    kind: str  # rotate (heading) | drive (map x) | arm (joints) | gripper (opening, m) | wait (s): the target
    target: object
    status: Status
    base_status: BaseStatus
    arm_status: ArmStatus
    start: object = None  # where the robot was when the segment began
    elapsed: float = 0.0

    def flipped(self) -> Segment:
        """The same segment run back to where it started."""
        target = self.elapsed if self.kind == "wait" else self.start
        return Segment(self.kind, target, self.status, self.base_status, self.arm_status)


class RosBackend(RobotBackend):
    name = "ros"

    def __init__(self, config: RosConfig, channel):
        self.config = config
        self.channel = channel  # AdapterProcess, or a fake in unit tests
        self._t = 0.0
        self._phase = Phase.AT_STORAGE
        self._idle_status = Status.ROTATE_TO_PARTICIPANT
        self._plan: list[Segment] = []
        self._stash: list[Segment] = []  # the forward tail while reversed (a second REVERSE resumes it)
        self._index = 0
        self._primitive: Primitive | None = None
        self._forward = True
        self._phase_before = self._phase
        self._status_before = self._idle_status
        self._held = False
        self._otp: Otp | None = None
        self._episode = 0
        self._command = (0.0, 0.0, 0.0)  # base linear, angular, arm (signed fraction of the joint limit)
        self._pose_seen = (0, -1e9)  # (count, monotonic time it changed)
        self._gripper_goal = 0  # id of the last gripper goal sent
        self._gripper_sent = (0, config.gripper_closed)  # (id, position) of that goal

    @classmethod
    def create(cls, config: RosConfig) -> RosBackend:
        from robot_bridge.ros.channel import AdapterProcess

        channel = AdapterProcess(config)
        channel.start()
        return cls(config, channel)

    # ------------------------------------------------------------ planning

    def _plan_for(self, primitive: Primitive, otp: Otp | None) -> list[Segment]:
        c = self.config
        poses = c.arm_poses
        seg = Segment
        if primitive is Primitive.APPROACH:
            return [
                seg(
                    "rotate",
                    c.heading_to_participant,
                    Status.TO_PARTICIPANT,
                    BaseStatus.ROTATING,
                    ArmStatus.STATIONARY,
                ),
                seg(
                    "drive",
                    c.participant_x,
                    Status.TO_PARTICIPANT,
                    BaseStatus.TO_PARTICIPANT,
                    ArmStatus.STATIONARY,
                ),
            ]
        if primitive is Primitive.REACH:
            goal = poses[(otp or self._otp or Otp.MIDDLE).value.lower()]
            return [seg("arm", goal, Status.PARTICIPANT_HANDOVER, BaseStatus.STATIONARY, ArmStatus.REACHING)]
        if primitive is Primitive.RETRACT:
            return [
                seg(
                    "arm",
                    poses["tuck"],
                    Status.PARTICIPANT_HANDOVER,
                    BaseStatus.STATIONARY,
                    ArmStatus.TUCKING,
                ),
                seg(
                    "rotate",
                    c.heading_to_storage,
                    Status.ROTATE_TO_OPERATOR,
                    BaseStatus.ROTATING,
                    ArmStatus.STATIONARY,
                ),
                seg(
                    "drive",
                    c.storage_x,
                    Status.TO_OPERATOR,
                    BaseStatus.TO_OPERATOR,
                    ArmStatus.STATIONARY,
                ),
            ]
        handover, still = Status.OPERATOR_HANDOVER, (BaseStatus.STATIONARY, ArmStatus.STATIONARY)
        exchange = [seg("wait", c.exchange_s, handover, *still)]
        if c.gripper_action:  # open for the experimenter, close on what they gave
            exchange = [seg("gripper", c.gripper_open, handover, *still), *exchange]
            exchange.append(seg("gripper", c.gripper_closed, handover, *still))
        return [
            seg("arm", poses["exchange"], handover, BaseStatus.STATIONARY, ArmStatus.REACHING),
            *exchange,
            seg("arm", poses["tuck"], handover, BaseStatus.STATIONARY, ArmStatus.TUCKING),
            seg(
                "rotate",
                c.heading_to_participant,
                Status.ROTATE_TO_PARTICIPANT,
                BaseStatus.ROTATING,
                ArmStatus.STATIONARY,
            ),
        ]

    # ------------------------------------------------------------ RobotBackend

    def execute(self, primitive: Primitive, otp: Otp | None) -> None:
        phases, where = _NEEDS[primitive]
        if self._phase not in phases:
            raise BackendRefusal(f"{primitive.value} needs the robot {where}")
        obs = self.channel.robot()
        if not self.channel.alive:
            raise BackendRefusal("the ROS adapter is not running")
        if obs.base is None or obs.joints is None:
            raise BackendRefusal(
                f"no tf {self.config.map_frame}->{self.config.base_frame} or {self.config.joint_states_topic} yet"
            )
        self._plan, self._stash, self._index = self._plan_for(primitive, otp), [], 0
        self._phase_before, self._status_before = self._phase, self._idle_status
        self._primitive, self._forward, self._held, self._phase = primitive, True, False, Phase.MOVING
        if otp is not None:
            self._otp = otp
        if primitive is Primitive.APPROACH:
            self._episode += 1

    def hold(self) -> None:
        if self._primitive is None:
            return
        self._held = True
        self._halt()
        self._cancel_gripper()

    def resume(self) -> None:
        self._held = False

    def reverse(self) -> None:
        if self._primitive is None:
            return
        current = self._plan[self._index]
        began = int(current.start is not None)  # else nothing of this segment to undo
        done = self._plan[: self._index + began]
        # what is left of this direction, the current segment afresh (a second REVERSE resumes it)
        tail = [
            Segment(current.kind, current.target, current.status, current.base_status, current.arm_status)
        ]
        tail += self._plan[self._index + 1 :]
        self._plan = [s.flipped() for s in reversed(done)] + self._stash
        self._stash, self._index = tail, 0
        self._forward = not self._forward
        if not self._plan:
            self._finish(cancelled=True)

    def stop(self) -> None:
        self._halt()
        self._cancel_gripper(always=True)
        self._primitive, self._plan, self._stash, self._held = None, [], [], False
        if self._phase is Phase.MOVING:
            self._phase = self._phase_before  # documented: after an e-stop move the robot back by hand

    def _cancel_gripper(self, always: bool = False) -> None:
        """A held (or, `always`, e-stopped) gripper goal is cancelled; a held gripper segment sends a fresh
        goal when it runs again."""
        running = self._primitive is not None and self._index < len(self._plan)
        seg = self._plan[self._index] if running else None
        gripping = seg is not None and seg.kind == "gripper"
        if gripping:
            seg.start = None
        if self.config.gripper_action and (gripping or always):
            self.channel.send({"op": "gripper_cancel"})

    def reset(self) -> None:
        self._halt()

    def _halt(self) -> None:
        self._command = (0.0, 0.0, 0.0)
        self.channel.send({"op": "halt"})

    def step(self, dt: float) -> None:
        self._t += dt
        if self._primitive is None:
            return
        if self._held:
            self._halt()  # keep the base stopped
            return
        obs = self.channel.robot()
        seg = self._plan[self._index]
        current = self._measure(seg.kind, obs)
        if current is None or time.monotonic() - obs.received > OBSERVATION_STALE_S:
            self._halt()  # blind (tf, joint_states or the adapter gone quiet): stop until it is back
            return
        if seg.start is None:
            seg.start = current
            if seg.kind == "gripper":
                self._gripper_goal += 1
                self._gripper_sent = (self._gripper_goal, seg.target)
                self.channel.send({"op": "gripper", "id": self._gripper_goal, "position": seg.target})
        seg.elapsed += dt
        v = w = 0.0
        arm = None
        c = self.config
        if seg.kind == "rotate":
            error = _wrap(seg.target - current)
            done = abs(error) <= c.heading_tolerance
            w = 0.0 if done else _clip(c.gain * error, c.max_angular)
        elif seg.kind == "drive":
            # the lab lies along map x: drive along the heading until x is reached
            error = (seg.target - current) / _along_x(obs.base[2])
            done = abs(error) <= c.position_tolerance
            v = 0.0 if done else _clip(c.gain * error, c.max_linear)
        elif seg.kind == "arm":
            errors = [t - q for t, q in zip(seg.target, current, strict=True)]
            largest = max(abs(e) for e in errors)
            done = largest <= c.joint_tolerance
            scale = 0.0 if done else min(c.gain, c.max_joint_speed / largest)
            arm = [e * scale for e in errors]
        elif seg.kind == "gripper":
            done = obs.gripper_done == self._gripper_goal
        else:
            done = seg.elapsed >= seg.target
        arm_fraction = 0.0 if arm is None else max(abs(a) for a in arm) / c.max_joint_speed
        if seg.arm_status is ArmStatus.TUCKING:
            arm_fraction = -arm_fraction
        self._command = (v, w, arm_fraction if self._forward else -arm_fraction)
        self.channel.send({"op": "move", "v": v, "w": w, "arm": arm or [0.0] * len(c.arm_joints)})
        if done:
            self._index += 1
            if self._index == len(self._plan):
                self._finish(cancelled=not self._forward)

    def _measure(self, kind: str, obs):
        if kind == "arm":
            return obs.joints
        if kind == "wait":
            return 0.0
        if kind == "gripper":
            return self._gripper_sent[1]  # the last commanded opening: where a reverse goes back to
        if obs.base is None:
            return None
        return obs.base[2] if kind == "rotate" else obs.base[0]

    def _finish(self, cancelled: bool) -> None:
        last = self._plan[-1] if self._plan else None
        if cancelled:
            self._phase, self._idle_status = self._phase_before, self._status_before
        else:
            self._phase = PHASE_AFTER[self._primitive]
            self._idle_status = last.status if last else self._idle_status
        self._primitive, self._plan, self._stash, self._held = None, [], [], False
        self._halt()

    def state(self) -> BackendState:
        obs = self.channel.robot()
        base = obs.base or (0.0, 0.0, 0.0)
        gripper = obs.gripper or (*TUCKED_GRIPPER, 0.0, 0.0, 0.0, 1.0)
        running = self._primitive is not None and not self._held
        if self._primitive is not None and self._index < len(self._plan):
            seg = self._plan[self._index]
            status = seg.status
            base_status, arm_status = seg.base_status, seg.arm_status
            if not self._forward:
                base_status = _BACKWARD_BASE.get(base_status, base_status)
                arm_status = _BACKWARD_ARM.get(arm_status, arm_status)
            progress = self._index / max(1, len(self._plan) + len(self._stash))
        else:
            status, base_status, arm_status, progress = self._idle_status, None, None, 0.0
        if not running:
            base_status, arm_status = BaseStatus.STATIONARY, ArmStatus.STATIONARY
        position, quaternion = OTP_GOALS[self._otp or Otp.MIDDLE]
        v, w, arm = self._command if running else (0.0, 0.0, 0.0)
        return BackendState(
            t=self._t,
            episode=self._episode,
            status=status,
            arm_status=arm_status,
            base_status=base_status,
            otp=self._otp,
            base_linear=_clip(v / BASE_MAX_SPEED, 1.0),
            base_angular=_clip(w / BASE_MAX_ANGULAR, 1.0),
            arm_linear=_clip(arm, 1.0),
            base_x=base[0],
            base_y=base[1],
            base_theta=base[2],
            gripper=tuple(gripper),
            handover_goal=(*position, *quaternion),
            primitive=self._primitive,
            progress=progress if self._forward else 1.0 - progress,
            held=self._held and self._primitive is not None,
        )

    def pose(self) -> np.ndarray | None:
        values, count = self.channel.body_pose()
        now = time.monotonic()
        if count != self._pose_seen[0]:
            self._pose_seen = (count, now)
        if values is None or now - self._pose_seen[1] > POSE_STALE_S:
            return None
        return np.asarray(values, dtype=np.float64).reshape(25, 4)

    def camera_source(self, lock):
        """The config's `sensor_msgs/CompressedImage` topics as camera frames (robot_bridge/camera.py)."""
        if not self.config.cameras:
            return None
        from robot_bridge.camera import jpeg_size

        def frames() -> list[tuple[str, bytes, int, int, float]]:
            out = []
            for camera, stamp, data in self.channel.camera_frames():
                size = jpeg_size(data)
                if size is not None:  # not a JPEG we can read: never sent on
                    out.append((camera, data, *size, stamp))
            return out

        return frames

    def close(self) -> None:
        self._halt()
        self.channel.close()

    def phase(self) -> Phase:
        return self._phase

    def with_phase(self, phase: Phase) -> RosBackend:
        """Tell the backend where the robot is when it does not start at the storage desk."""
        self._phase = phase
        return self

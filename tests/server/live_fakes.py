"""Fakes for the server's unit tests: a command link that records what was published, robot states, poses."""

from __future__ import annotations

import asyncio
import itertools
import time
import uuid

import numpy as np

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.vocabulary import Control, Primitive
from robot_bridge.lab import OTP_GOALS, TUCKED_GRIPPER
from robot_bridge.protocol import CommandAck, PoseFrame, PrimitiveCommand, RobotState, new_command
from server.api_models import Mode
from server.hub import Hub
from server.live import LiveSession
from server.policy_port import ConstantPolicy
from server.recorder import Recorder
from server.settings import Settings

TUCKED = (*TUCKED_GRIPPER, 0.0, 0.0, 0.0, 1.0)
EXTENDED = (*OTP_GOALS[Otp.MIDDLE][0], 0.0, 0.0, 0.0, 1.0)


class FakeLink:
    """Records each published command with the server's safety state at that moment."""

    def __init__(self) -> None:
        self.live: LiveSession | None = None
        self.sent: list[tuple[object, bool, str | None]] = []  # (command, e-stop latched, lease holder)
        self.recorded_before_send: list[bool] = []
        self.db_path: str | None = None
        self._seq = itertools.count(1)

    def make_command(self, action, otp=None):
        return new_command(
            action, sender="test-server", seq=next(self._seq), command_id=uuid.uuid4().hex, otp=otp
        )

    def publish(self, command) -> None:
        live = self.live
        self.sent.append((command, live.estop.latched, live.lease.holder))
        if self.db_path:  # recorded = in the study record's journal (server/journal.py) or already in SQLite
            import sqlite3

            from server.journal import journal_path, read_entries

            journaled = any(
                item[1][0] == command.command_id
                for entry in read_entries(journal_path(self.db_path))
                for item in entry.items
                if "INTO commands" in item[0]
            )
            with sqlite3.connect(self.db_path) as conn:
                found = conn.execute(
                    "SELECT count(*) FROM commands WHERE id = ?", [command.command_id]
                ).fetchone()[0]
            self.recorded_before_send.append(journaled or found == 1)

    def names(self) -> list[str]:
        return [
            c.primitive.value if isinstance(c, PrimitiveCommand) else c.control.value for c, _, _ in self.sent
        ]

    def ack(self, accepted: bool = True, index: int = -1) -> CommandAck:
        command = self.sent[index][0]
        ack = CommandAck(
            robot_id="r1",
            command_id=command.command_id,
            seq=command.seq,
            accepted=accepted,
            received_at=time.time(),
        )
        self.live.on_ack(ack)
        return ack


def state(
    seq: int = 1,
    *,
    status=Status.ROTATE_TO_PARTICIPANT,
    base=BaseStatus.STATIONARY,
    arm=ArmStatus.STATIONARY,
    primitive: Primitive | None = None,
    progress: float = 0.0,
    held: bool = False,
    gripper=TUCKED,
    estopped: bool = False,
    t: float = 0.0,
) -> RobotState:
    return RobotState(
        robot_id="r1",
        seq=seq,
        stamp=time.time(),
        t=t,
        episode=0,
        status=status,
        arm_status=arm,
        base_status=base,
        otp=Otp.MIDDLE,
        base_linear=0.0,
        base_angular=0.0,
        arm_linear=0.0,
        base_x=-2.0,
        base_y=0.0,
        base_theta=-3.07,
        gripper=gripper,
        handover_goal=EXTENDED,
        primitive=primitive,
        progress=progress,
        held=held,
        estopped=estopped,
    )


AT_STORAGE = dict(status=Status.ROTATE_TO_PARTICIPANT)
AT_PARTICIPANT = dict(status=Status.PARTICIPANT_HANDOVER)
HOLDING_OUT = dict(status=Status.PARTICIPANT_HANDOVER, gripper=EXTENDED)


def pose(seq: int, t: float) -> PoseFrame:
    keypoints = np.full((25, 4), 0.1)
    keypoints[:, 3] = 0.9
    return PoseFrame(seq=seq, stamp=time.time(), t=t, keypoints=keypoints)


def make_settings(tmp_path, **overrides) -> Settings:
    values = dict(
        database=tmp_path / "study.db",
        zenoh_enabled=False,
        scene_enabled=False,
        policy="constant",
        grace_period_s=0.2,
        proposal_expiry_s=0.3,
        reject_cooldown_s=0.0,
        telemetry_flush_s=0.05,
    )
    values.update(overrides)
    return Settings(**values)


class Rig:
    """A LiveSession on a real study-record file with a fake link and the constant policy."""

    def __init__(self, settings: Settings, session: bool = True):
        from server import live_record as rec
        from server.store import open_store

        self.settings = settings
        self.hub = Hub()
        self.messages: list = []
        self.hub.publish = self.messages.append  # type: ignore[method-assign]
        self.recorder = Recorder(settings.database, settings.telemetry_flush_s).start()
        self.link = FakeLink()
        self.link.db_path = str(settings.database)
        self.live = LiveSession(
            "r1",
            settings=settings,
            recorder=self.recorder,
            hub=self.hub,
            policy=ConstantPolicy("r1"),
            link=self.link,
        )
        self.link.live = self.live
        self.live.on_alive(True)
        self.t = 0.0
        self.seq = 0
        if session:
            setup = open_store(settings.database)
            with setup.conn:
                sid, started = rec.start_live_session(
                    setup, "r1", settings.default_mode.value, None, "constant-1"
                )
            setup.close()
            self.live.bind_session(sid, started, None)

    def feed(self, steps: int = 1, **state_kwargs) -> None:
        """`steps` policy steps (0.1 s of robot time each) with the robot in the given state."""
        for _ in range(steps):
            self.seq += 1
            self.live.on_state(state(self.seq, t=self.t, **state_kwargs))
            self.live.on_pose(pose(self.seq, self.t))
            self.t += 0.1

    def arm_auto(self) -> None:
        """Auto mode, armed (the route and its rules: tests/server/test_arming.py)."""
        self.live.mode = Mode.AUTO
        self.live.armed_at = time.time()

    def proposals(self) -> list:
        return [m.proposal for m in self.messages if m.type == "proposal"]

    def close(self) -> None:
        self.recorder.close()


def run(coro):
    return asyncio.get_event_loop_policy().new_event_loop().run_until_complete(coro)


__all__ = [
    "FakeLink",
    "Rig",
    "state",
    "pose",
    "make_settings",
    "AT_STORAGE",
    "AT_PARTICIPANT",
    "HOLDING_OUT",
    "Control",
]

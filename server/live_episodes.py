"""From a robot's live state to the study's structure: decision points, FACT rows and episodes.

- `decision_point(state)`: which question the policy answers now (None while a
  primitive runs or is held).
- `FactRowBuilder`: one FACT row per 0.1 s of session time, from the latest
  robot state and pose, for the `frames` table (so `export` works on live
  sessions exactly as on imported ones).
- `EpisodeTracker`: the FACT rule - an episode starts when the base status
  becomes TO PARTICIPANT - and the per-episode summary of `policy.episodes`.
  Holds, resumes and reverses inside a primitive stay in their episode: a base
  that starts again toward the participant while the robot is still in the
  episode's TO PARTICIPANT phase (a held or reversed approach going on) is no
  new start, nor is a reversed drive back from the storage desk (status TO
  OPERATOR). The episode's OTP is the one used while reaching at the
  participant, none when no transfer was reached for (an aborted episode).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from migrations.m001_study_record import ROBOT_STATE_COLUMNS
from policy.episodes import EpisodeSummary, summarise_episodes
from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.fact_session import FactSession
from policy.vocabulary import STEP_S, DecisionPoint
from robot_bridge.protocol import RobotState
from server.fact_io import FRAME_COLUMNS

EXTENDED_GRIPPER_X = 0.6  # m in the base frame: tucked is 0.30, the OTP goals 0.85
AT_PARTICIPANT = (Status.TO_PARTICIPANT, Status.PARTICIPANT_HANDOVER)
EMPTY_EMOTION = np.zeros(20, np.float64).tobytes()
INSERT_FRAME_SQL = f"INSERT OR IGNORE INTO frames ({', '.join(FRAME_COLUMNS)}) VALUES ({', '.join('?' * len(FRAME_COLUMNS))})"


def decision_point(state: RobotState) -> DecisionPoint | None:
    """The decision the robot waits for, judged from its state alone (robust to restarts)."""
    if state.estopped or state.held or (state.primitive is not None and state.progress < 1.0):
        return None
    if state.base_status not in (None, BaseStatus.STATIONARY) or state.arm_status not in (
        None,
        ArmStatus.STATIONARY,
    ):
        return None  # still moving, e.g. between a primitive's end and the next state
    if state.status in AT_PARTICIPANT:
        extended = state.gripper[0] > EXTENDED_GRIPPER_X
        return DecisionPoint.TRANSFER_COMPLETE if extended else DecisionPoint.START_TRANSFER
    return DecisionPoint.START_EPISODE


def _text(value) -> str | None:
    return None if value is None else value.value


def robot_values(state: RobotState) -> list[float]:
    values = [
        state.base_linear,
        state.base_angular,
        state.arm_linear,
        state.base_x,
        state.base_y,
        state.base_theta,
    ]
    values += list(state.gripper) + list(state.handover_goal)
    assert len(values) == len(ROBOT_STATE_COLUMNS)
    return [float(v) for v in values]


@dataclass
class EpisodeTracker:
    """Numbers episodes by the FACT rule and summarises each when the next one starts."""

    number: int = 0  # FACT numbering: rows before the first start belong to episode 0
    started: bool = False
    start_time_s: float = 0.0
    _prev_base: BaseStatus | None = None
    _prev_status: Status | None = None
    _rows: list[tuple[float, int, int, int, int]] = field(
        default_factory=list
    )  # time, status, arm, base, otp

    def observe(self, time_s: float, state: RobotState) -> tuple[int | None, EpisodeSummary | None]:
        """Record one 0.1 s row; returns (number of an episode that just started, summary of the one that ended)."""
        begun = (
            state.base_status == BaseStatus.TO_PARTICIPANT
            and self._prev_base != BaseStatus.TO_PARTICIPANT
            and state.status in (None, Status.TO_PARTICIPANT)  # not a reversed drive back from storage
            and not (self.started and self._prev_status == Status.TO_PARTICIPANT)  # the same approach resumed
        )
        self._prev_base, self._prev_status = state.base_status, state.status
        finished = None
        started = None
        if begun:
            if self.started:
                finished = self.finish()
                self.number += 1
            self.started, self.start_time_s, started = True, time_s, self.number
        code = lambda v: -1 if v is None else v.code  # noqa: E731
        self._rows.append(
            (time_s, code(state.status), code(state.arm_status), code(state.base_status), code(state.otp))
        )
        return started, finished

    def finish(self) -> EpisodeSummary | None:
        """Summary of the rows since the last episode start (None if there are none)."""
        if not self._rows:
            return None
        rows = np.array(self._rows, np.float64)
        self._rows = []
        session = FactSession.empty("live", len(rows))
        session.time = rows[:, 0].copy()
        session.episode[:] = self.number
        for k, column in enumerate(("status", "arm status", "base status", "handover status"), start=1):
            session.codes(column)[:] = rows[:, k].astype(np.int8)
        summary = summarise_episodes(session)[0]
        at_participant = (rows[:, 2] == ArmStatus.REACHING.code) & (
            rows[:, 1] == Status.PARTICIPANT_HANDOVER.code
        )
        used = rows[at_participant, 4].astype(np.int64)
        used = used[used >= 0]
        otp = Otp.from_code(int(np.bincount(used).argmax())).value if used.size else None
        return replace(summary, otp=otp)  # the OTP of the transfer; none if the arm never reached for one


class FactRowBuilder:
    """Builds the `frames` row of each 0.1 s step of a live session."""

    def __init__(self, session_id: int):
        self.session_id = session_id
        self.step = 0

    def row(self, episode: int, state: RobotState, pose: np.ndarray | None) -> tuple:
        pose_blob = (np.zeros(100) if pose is None else np.asarray(pose, np.float64).reshape(100)).tobytes()
        row = (
            self.session_id,
            self.step,
            STEP_S * self.step,
            episode,
            _text(state.status),
            None,
            None,
            _text(state.arm_status),
            _text(state.base_status),
            _text(state.otp),
            *robot_values(state),
            EMPTY_EMOTION,
            pose_blob,
            None,
        )
        self.step += 1
        return row


def otp_or_default(otp: Otp | str | None) -> Otp:
    return Otp(otp) if otp else Otp.MIDDLE

"""`SessionLog`: the 10 Hz FACT rows and the episodes of one live session, written to the study record.

A LiveSession owns one while it is bound to a session; `tick` writes the rows
due by wall-clock session time (catching up after a stall, bounded), and
announces episodes on the hub as they start and finish.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from policy.episodes import EpisodeSummary
from robot_bridge.protocol import RobotState
from server import live_record as rec
from server.api_models import EpisodeMsg, EpisodeView
from server.live_episodes import INSERT_FRAME_SQL, STEP_S, EpisodeTracker, FactRowBuilder

MAX_CATCH_UP_ROWS = 50


class SessionLog:
    def __init__(self, session_id: int, started_at: float, recorder, publish: Callable[[object], None]):
        self.session_id, self.started_at = session_id, started_at
        self.recorder, self.publish = recorder, publish
        self.episodes = EpisodeTracker()
        self.rows = FactRowBuilder(session_id)

    def tick(self, now: float, state: RobotState | None, pose: np.ndarray | None) -> None:
        if state is None:
            return
        due = int((now - self.started_at) / STEP_S)
        for _ in range(min(due - self.rows.step + 1, MAX_CATCH_UP_ROWS)):
            self._write_row(state, pose)

    def finish(self) -> None:
        """The session ends (or is replaced): summarise the running episode."""
        if self.episodes.started:
            self._episode_ended(self.episodes.finish())

    def _write_row(self, state: RobotState, pose: np.ndarray | None) -> None:
        time_s = STEP_S * self.rows.step
        started, finished = self.episodes.observe(time_s, state)
        if finished is not None:
            self._episode_ended(finished)
        if started is not None:
            self.recorder.telemetry(rec.INSERT_EPISODE, (self.session_id, started, time_s))
            self.publish(EpisodeMsg(episode=EpisodeView(
                session_id=self.session_id, number=started, start_time_s=time_s, end_time_s=None, handover_type=None,
                otp=None, length_s=None, pause_work_s=None, pause_storage_s=None, annotation=None)))  # fmt: skip
        self.recorder.telemetry(INSERT_FRAME_SQL, self.rows.row(self.episodes.number, state, pose))

    def _episode_ended(self, s: EpisodeSummary | None) -> None:
        if s is None:
            return
        self.recorder.telemetry(rec.INSERT_EPISODE, (self.session_id, s.number, s.start_time_s))
        self.recorder.telemetry(rec.FINISH_EPISODE, (s.end_time_s, s.handover_type, s.otp, s.length_s, s.pause_work_s,
                                                     s.pause_storage_s, self.session_id, s.number))  # fmt: skip
        self.publish(EpisodeMsg(episode=EpisodeView(
            session_id=self.session_id, number=s.number, start_time_s=s.start_time_s, end_time_s=s.end_time_s,
            handover_type=s.handover_type, otp=s.otp, length_s=s.length_s, pause_work_s=s.pause_work_s,
            pause_storage_s=s.pause_storage_s, annotation=None)))  # fmt: skip

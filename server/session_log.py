"""`SessionLog`: the 10 Hz FACT rows and the episodes of one live session, written to the study record.

A LiveSession owns one while it is bound to a session; `tick` writes the rows
due by wall-clock session time (catching up after a stall, bounded), and
announces episodes on the hub as they start and finish. Each episode records
the autonomy mode in force when it started (`mode`) and every mode in force
during it (`modes`, joined by `+`); its `handover_type` is the observer's label
(`server.study.add_annotation` writes it), never overwritten by the summary.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from policy.episodes import EpisodeSummary
from policy.vocabulary import STEP_S
from robot_bridge.protocol import RobotState
from server.api_models import EpisodeMsg, EpisodeView
from server.live_episodes import INSERT_FRAME_SQL, EpisodeTracker, FactRowBuilder

MAX_CATCH_UP_ROWS = 50
INSERT_EPISODE = (
    "INSERT OR IGNORE INTO episodes (session_id, number, start_time_s, mode, modes) VALUES (?, ?, ?, ?, ?)"
)
FINISH_EPISODE = (
    "UPDATE episodes SET end_time_s = ?, handover_type = coalesce(handover_type, ?), otp = ?, length_s = ?,"
    " pause_work_s = ?, pause_storage_s = ?, modes = ? WHERE session_id = ? AND number = ?"
)


class SessionLog:
    def __init__(
        self,
        session_id: int,
        started_at: float,
        recorder,
        publish: Callable[[object], None],
        mode: Callable[[], str] = lambda: None,
    ):
        self.session_id, self.started_at = session_id, started_at
        self.recorder, self.publish, self.mode = recorder, publish, mode
        self.episodes = EpisodeTracker()
        self.rows = FactRowBuilder(session_id)
        self.modes: list[str] = []  # modes in force during the current episode, in order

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
        mode = self.mode()
        if started is not None:
            self.modes = [mode]
            self.recorder.telemetry(INSERT_EPISODE, (self.session_id, started, time_s, mode, mode))
            self.publish(
                EpisodeMsg(
                    episode=EpisodeView(
                        session_id=self.session_id,
                        number=started,
                        start_time_s=time_s,
                        end_time_s=None,
                        handover_type=None,
                        otp=None,
                        length_s=None,
                        pause_work_s=None,
                        pause_storage_s=None,
                        mode=mode,
                        modes=mode,
                        annotation=None,
                    )
                )
            )
        elif self.modes and mode != self.modes[-1]:
            self.modes.append(mode)
        self.recorder.telemetry(INSERT_FRAME_SQL, self.rows.row(self.episodes.number, state, pose))

    def _episode_ended(self, s: EpisodeSummary | None) -> None:
        if s is None:
            return
        mode, modes = (self.modes[0], "+".join(self.modes)) if self.modes else (None, None)
        self.recorder.telemetry(INSERT_EPISODE, (self.session_id, s.number, s.start_time_s, mode, modes))
        self.recorder.telemetry(
            FINISH_EPISODE,
            (
                s.end_time_s,
                s.handover_type,
                s.otp,
                s.length_s,
                s.pause_work_s,
                s.pause_storage_s,
                modes,
                self.session_id,
                s.number,
            ),
        )
        self.publish(
            EpisodeMsg(
                episode=EpisodeView(
                    session_id=self.session_id,
                    number=s.number,
                    start_time_s=s.start_time_s,
                    end_time_s=s.end_time_s,
                    handover_type=s.handover_type,
                    otp=s.otp,
                    length_s=s.length_s,
                    pause_work_s=s.pause_work_s,
                    pause_storage_s=s.pause_storage_s,
                    mode=mode,
                    modes=modes,
                    annotation=None,
                )
            )
        )

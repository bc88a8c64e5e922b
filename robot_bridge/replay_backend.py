"""`ReplayBackend`: a recorded FACT session played back as a live robot and participant.

Time advances with `step` (the bridge scales it by `--speed`); the current row
is the last one whose `time (s)` is not after the playback time. `samples`
hands the bridge every row played since its last call, so each recorded row is
published exactly once and in order whatever `--rate` and `--speed` are (while
paused, the current row repeats at the publish rate). A recording cannot execute
primitives: those commands are refused as unsupported. Playback starts paused
(so a server that attaches late misses nothing) unless `autoplay`; RESUME plays,
HOLD pauses, ESTOP pauses until RESET and a RESUME.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from policy.fact_csv import read_fact_csv
from policy.fact_schema import Otp
from policy.fact_session import FactSession
from policy.vocabulary import Control, Primitive
from robot_bridge.backend import BackendRefusal, BackendState, RobotBackend

_ROBOT_COLUMNS = (
    "base (linear)",
    "base (angular)",
    "arm (linear)",
    "base (x)",
    "base (y)",
    "base (theta)",
)
_GRIPPER = tuple(f"gripper ({a})" for a in ("x", "y", "z", "qx", "qy", "qz", "qw"))
_GOAL = tuple(f"handover_goal ({a})" for a in ("x", "y", "z", "qx", "qy", "qz", "qw"))
MAX_ROWS_PER_CALL = 500  # a stalled loop catches up over several publishes, not in one burst


class ReplayBackend(RobotBackend):
    name = "replay"
    primitives: tuple[Primitive, ...] = ()
    controls = (Control.HOLD, Control.RESUME, Control.ESTOP, Control.RESET)
    lossless_stream = True  # nothing moves, so blocking the loop on a full queue is safe

    def __init__(self, session: FactSession, autoplay: bool = False):
        if len(session) == 0:
            raise ValueError(f"FACT session {session.name!r} has no rows to replay")
        self.session = session
        self._t = float(session.time[0])
        self._row = 0
        self._reported = -1  # last row handed out by `samples`
        self._paused = not autoplay
        self._cols = {name: session.values(name) for name in (*_ROBOT_COLUMNS, *_GRIPPER, *_GOAL)}

    @classmethod
    def from_file(cls, path: str | Path, autoplay: bool = False) -> ReplayBackend:
        return cls(read_fact_csv(path), autoplay=autoplay)

    @property
    def row(self) -> int:
        return self._row

    @property
    def finished(self) -> bool:
        return self._row == len(self.session) - 1

    def execute(self, primitive: Primitive, otp: Otp | None) -> None:
        raise BackendRefusal(
            "replay plays a recorded session; it cannot execute primitives", unsupported=True
        )

    def hold(self) -> None:
        self._paused = True

    def resume(self) -> None:
        self._paused = False

    def reverse(self) -> None:
        raise BackendRefusal("replay cannot reverse a recorded session", unsupported=True)

    def stop(self) -> None:
        self._paused = True

    def reset(self) -> None:
        pass  # stays paused: nothing resumes by itself

    def step(self, dt: float) -> None:
        if self._paused or self.finished:
            return
        self._t += dt
        row = int(np.searchsorted(self.session.time, self._t, side="right")) - 1
        self._row = min(max(row, 0), len(self.session) - 1)

    def samples(self) -> list[tuple[BackendState, np.ndarray | None]]:
        """Every row played since the last call, once each (at most MAX_ROWS_PER_CALL); else the current row."""
        first = self._reported + 1
        if first > self._row:
            rows = [self._row]
        else:
            rows = list(range(first, min(self._row, first + MAX_ROWS_PER_CALL - 1) + 1))
        self._reported = rows[-1]
        return [(self.state_at(r), self.pose_at(r)) for r in rows]

    def state(self) -> BackendState:
        return self.state_at(self._row)

    def pose(self) -> np.ndarray | None:
        return self.pose_at(self._row)

    def state_at(self, r: int) -> BackendState:
        s = self.session
        col = self._cols
        return replace(
            _EMPTY,
            t=float(s.time[r]),
            episode=int(s.episode[r]),
            status=s.category("status", r),
            arm_status=s.category("arm status", r),
            base_status=s.category("base status", r),
            otp=s.category("handover status", r),
            base_linear=float(col["base (linear)"][r]),
            base_angular=float(col["base (angular)"][r]),
            arm_linear=float(col["arm (linear)"][r]),
            base_x=float(col["base (x)"][r]),
            base_y=float(col["base (y)"][r]),
            base_theta=float(col["base (theta)"][r]),
            gripper=tuple(float(col[c][r]) for c in _GRIPPER),
            handover_goal=tuple(float(col[c][r]) for c in _GOAL),
            held=self._paused,
        )

    def pose_at(self, r: int) -> np.ndarray | None:
        keypoints = self.session.pose[r].reshape(25, 4).copy()
        return None if not keypoints.any() else keypoints  # all zeros: no pose message yet


_EMPTY = BackendState()

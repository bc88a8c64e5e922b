"""Per-episode summaries of a FACT session (type, OTP, length, pauses), as the study tables report them.

Definitions (docs/DATA.md): an episode is the run of rows with one `episode`
number; its length runs from its first to its last step; the pause at the work
desk is the time in PARTICIPANT HANDOVER with the arm STATIONARY (the robot
waiting at the participant), the pause at the storage desk is the time in
OPERATOR HANDOVER plus the time the base stands STATIONARY in ROTATE TO
PARTICIPANT (waiting at the storage desk to start the next episode).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from policy.fact_schema import ArmStatus, BaseStatus, HandoverType, Otp, Quality, Status
from policy.fact_session import FactSession
from policy.vocabulary import STEP_S


@dataclass(frozen=True)
class EpisodeSummary:
    number: int
    start_time_s: float
    end_time_s: float
    handover_type: str | None
    otp: str | None
    quality: str | None
    length_s: float
    pause_work_s: float
    pause_storage_s: float

    def as_dict(self) -> dict:
        return asdict(self)


def _most_common(codes: np.ndarray, enum: type) -> str | None:
    valid = codes[codes >= 0]
    if valid.size == 0:
        return None
    return enum.from_code(int(np.bincount(valid).argmax())).value


def summarise_episodes(session: FactSession) -> list[EpisodeSummary]:
    status = session.codes("status")
    arm = session.codes("arm status")
    base = session.codes("base status")
    out: list[EpisodeSummary] = []
    if len(session) == 0:
        return out
    boundaries = np.flatnonzero(np.diff(session.episode)) + 1
    for rows in np.split(np.arange(len(session)), boundaries):
        waiting_at_participant = (status[rows] == Status.PARTICIPANT_HANDOVER.code) & (
            arm[rows] == ArmStatus.STATIONARY.code
        )
        at_storage = (status[rows] == Status.OPERATOR_HANDOVER.code) | (
            (status[rows] == Status.ROTATE_TO_PARTICIPANT.code) & (base[rows] == BaseStatus.STATIONARY.code)
        )
        # The OTP of an episode is the one used for the transfer (the last one set while reaching).
        reaching = rows[arm[rows] == ArmStatus.REACHING.code]
        otp_rows = reaching if reaching.size else rows
        out.append(
            EpisodeSummary(
                number=int(session.episode[rows[0]]),
                start_time_s=float(session.time[rows[0]]),
                end_time_s=float(session.time[rows[-1]]),
                handover_type=_most_common(session.codes("handover type")[rows], HandoverType),
                otp=_most_common(session.codes("handover status")[otp_rows], Otp),
                quality=_most_common(session.codes("handover quality")[rows], Quality),
                length_s=round(len(rows) * STEP_S, 6),
                pause_work_s=round(float(waiting_at_participant.sum()) * STEP_S, 6),
                pause_storage_s=round(float(at_storage.sum()) * STEP_S, 6),
            )
        )
    return out

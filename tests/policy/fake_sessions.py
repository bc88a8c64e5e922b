"""Small hand-built FACT sessions for the policy tests (no simulator needed).

Each episode follows the FACT phase order with fixed phase lengths; the
participant gives a clear cue in the 5 s before each key time (a wrist raised
before an episode start, leaning forward before a transfer start, the other
wrist before a transfer complete) and leans towards the OTP side.
"""

from __future__ import annotations

import numpy as np

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.fact_session import FactSession
from policy.keypoints import KEYPOINT_INDEX

# (status, base, arm, rows) of one episode, starting at the episode start.
EPISODE_PHASES: tuple[tuple[Status, BaseStatus, ArmStatus, int], ...] = (
    (Status.TO_PARTICIPANT, BaseStatus.TO_PARTICIPANT, ArmStatus.STATIONARY, 55),
    (Status.PARTICIPANT_HANDOVER, BaseStatus.STATIONARY, ArmStatus.STATIONARY, 60),
    (Status.PARTICIPANT_HANDOVER, BaseStatus.STATIONARY, ArmStatus.REACHING, 50),
    (Status.PARTICIPANT_HANDOVER, BaseStatus.STATIONARY, ArmStatus.STATIONARY, 60),
    (Status.PARTICIPANT_HANDOVER, BaseStatus.STATIONARY, ArmStatus.TUCKING, 50),
    (Status.ROTATE_TO_OPERATOR, BaseStatus.ROTATING, ArmStatus.STATIONARY, 20),
    (Status.TO_OPERATOR, BaseStatus.TO_OPERATOR, ArmStatus.STATIONARY, 60),
    (Status.OPERATOR_HANDOVER, BaseStatus.STATIONARY, ArmStatus.REACHING, 20),
    (Status.OPERATOR_HANDOVER, BaseStatus.STATIONARY, ArmStatus.TUCKING, 20),
    (Status.ROTATE_TO_PARTICIPANT, BaseStatus.ROTATING, ArmStatus.STATIONARY, 20),
    (Status.ROTATE_TO_PARTICIPANT, BaseStatus.STATIONARY, ArmStatus.STATIONARY, 60),
)
EPISODE_ROWS = sum(p[3] for p in EPISODE_PHASES)
LEAD_IN_ROWS = 80  # robot waits at storage before the first episode
# Offsets of the key rows from the episode start.
TRANSFER_START_OFFSET = 55 + 60
TRANSFER_COMPLETE_OFFSET = 55 + 60 + 50 + 60


def _set(pose: np.ndarray, rows: slice, keypoint: str, field: int, value: float) -> None:
    pose[rows, 4 * KEYPOINT_INDEX[keypoint] + field] = value


def make_session(
    name: str, episodes: int, seed: int = 0, otps: list[Otp] | None = None, cues: bool = True
) -> FactSession:
    rng = np.random.default_rng(seed)
    n = LEAD_IN_ROWS + episodes * EPISODE_ROWS
    s = FactSession.empty(name, n)
    s.categories[:, :] = -1
    codes = {c: s.codes(c) for c in ("status", "base status", "arm status", "handover status")}
    codes["status"][:LEAD_IN_ROWS] = Status.ROTATE_TO_PARTICIPANT.code
    codes["base status"][:LEAD_IN_ROWS] = BaseStatus.STATIONARY.code
    codes["arm status"][:LEAD_IN_ROWS] = ArmStatus.STATIONARY.code
    pose = s.pose
    pose[:] = rng.normal(0.0, 0.02, pose.shape)
    pose[:, 3::4] = 0.9
    otps = otps or [list(Otp)[rng.integers(0, 2)] for _ in range(episodes)]  # LEFT or MIDDLE
    row = LEAD_IN_ROWS
    for e in range(episodes):
        start = row
        s.episode[start:] = e
        for status, base, arm, rows in EPISODE_PHASES:
            codes["status"][row : row + rows] = status.code
            codes["base status"][row : row + rows] = base.code
            codes["arm status"][row : row + rows] = arm.code
            row += rows
        codes["handover status"][start - 50 : row] = otps[e].code
        if cues:
            _set(pose, slice(start - 50, start), "left_wrist", 1, 0.8)
            _set(
                pose,
                slice(start + TRANSFER_START_OFFSET - 50, start + TRANSFER_START_OFFSET),
                "nose",
                2,
                -0.6,
            )
            _set(
                pose,
                slice(start + TRANSFER_COMPLETE_OFFSET - 50, start + TRANSFER_COMPLETE_OFFSET),
                "right_wrist",
                1,
                0.8,
            )
            lean = {Otp.LEFT: 0.5, Otp.MIDDLE: 0.0, Otp.RIGHT: -0.5}[otps[e]]
            pose[start - 50 : start + TRANSFER_START_OFFSET, 0::4] += lean
    return s


def make_sessions(count: int, episodes: int = 5, seed: int = 0) -> list[FactSession]:
    return [make_session(f"p{i + 1}", episodes, seed=seed + i) for i in range(count)]

"""Shared fixtures: small FACT sessions built in the test (no third-party data in the repo)."""

from __future__ import annotations

import numpy as np
import pytest

from policy.fact_schema import ArmStatus, BaseStatus, HandoverType, Otp, Quality, Status
from policy.fact_session import FactSession


def make_fact_session(
    name: str = "p1_2022-07-25", rows: int = 300, episodes: int = 3, seed: int = 0
) -> FactSession:
    """A plausible FACT session: episodes cycling through the phases, noisy pose, float64 values."""
    rng = np.random.default_rng(seed)
    session = FactSession.empty(name, rows)
    session.time = np.array([0.1 * i for i in range(rows)])  # exactly as the published files: 0.1 * i
    per_episode = rows // episodes
    session.episode = np.minimum(np.arange(rows) // per_episode, episodes - 1)
    phases = [
        (Status.TO_PARTICIPANT, BaseStatus.TO_PARTICIPANT, ArmStatus.STATIONARY),
        (Status.PARTICIPANT_HANDOVER, BaseStatus.STATIONARY, ArmStatus.REACHING),
        (Status.PARTICIPANT_HANDOVER, BaseStatus.STATIONARY, ArmStatus.TUCKING),
        (Status.ROTATE_TO_OPERATOR, BaseStatus.ROTATING, ArmStatus.STATIONARY),
        (Status.TO_OPERATOR, BaseStatus.TO_OPERATOR, ArmStatus.STATIONARY),
        (Status.OPERATOR_HANDOVER, BaseStatus.STATIONARY, ArmStatus.STATIONARY),
        (Status.ROTATE_TO_PARTICIPANT, BaseStatus.ROTATING, ArmStatus.STATIONARY),
    ]
    for i in range(rows):
        within = (i % per_episode) * len(phases) // per_episode
        status, base, arm = phases[min(within, len(phases) - 1)]
        ep = session.episode[i]
        session.categories[i] = [
            status.code,
            [Quality.GOOD.code, Quality.BAD.code, -1][ep % 3],
            [HandoverType.ROBOT_TO_HUMAN.code, HandoverType.HUMAN_TO_ROBOT.code, HandoverType.BOTH.code][
                ep % 3
            ],
            arm.code,
            base.code,
            [Otp.MIDDLE.code, Otp.LEFT.code, Otp.RIGHT.code][ep % 3],
        ]
    session.numeric[:] = rng.uniform(-1, 1, session.numeric.shape)
    session.pose[:5] = 0.0  # before the first pose message keypoints are 0
    return session


def with_cell(data: bytes, line: int, column: int, text: bytes) -> bytes:
    """A FACT file's bytes (CRLF lines) with the cell at the 1-based `line` and 0-based `column` replaced."""
    lines = data.split(b"\r\n")
    fields = lines[line - 1].split(b",")
    fields[column] = text
    lines[line - 1] = b",".join(fields)
    return b"\r\n".join(lines)


@pytest.fixture
def fact_session() -> FactSession:
    return make_fact_session()

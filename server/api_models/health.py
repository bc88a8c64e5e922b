"""REST: health (no token), who am I, the live configuration."""

from __future__ import annotations

from typing import Literal

from server.api_models.common import API_VERSION, Role, _Model


class RobotHealth(_Model):
    robot_id: str
    alive: bool  # liveliness token present
    last_state_age_s: float | None  # seconds since the last RobotState arrived
    link_problem: str | None = None  # why commands (but ESTOP and HOLD) are refused now, e.g. two bridges
    malformed: int = 0  # robot -> server payloads that did not decode
    malformed_by_reason: dict[str, int] = {}  # "<key> <reason>" -> count ("state robot_state.seq: int_type")


class RefusedRobot(_Model):
    """A robot that announced itself but is not attached: it is never commanded."""

    robot_id: str
    reason: str  # e.g. no reply to its info query, another protocol version


class RecordingHealth(_Model):
    """How far the study record's writer is behind the live loop (it never makes the live loop wait)."""

    behind_s: float  # age of the oldest record not yet in SQLite (0 when caught up)
    pending: int  # records queued for SQLite (journal entries + telemetry)
    pending_journal_entries: int  # of those, durable ones: safe in the journal file, replayed after a crash
    pending_telemetry: int
    telemetry_shed: int  # telemetry not kept because the queue was full (bounded)
    telemetry_failed: int  # telemetry statements SQLite refused (logged)
    journal_entries_failed: int  # durable entries SQLite refused (kept in <database>.record-journal.rejected)


class HealthView(_Model):
    status: Literal["ok"] = "ok"
    server_version: str
    api_version: int = API_VERSION
    schema_version: int
    protocol_version: int
    robots: list[RobotHealth]
    refused_robots: list[RefusedRobot] = []
    recording: RecordingHealth | None = None


class MeView(_Model):
    role: Role


class ConfigView(_Model):
    """What a page needs to draw controls: timings, thresholds, the 3D scene."""

    grace_period_s: float
    proposal_expiry_s: float
    max_prediction_age_s: float
    thresholds: dict[str, list[float]]  # classifier -> per-class thresholds
    vote_window_s: float
    scene_url: str | None  # viser page to embed, if the scene runs
    model_version: str | None

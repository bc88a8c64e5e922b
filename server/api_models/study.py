"""REST: participants, sessions, stages, episodes and the observer's annotations."""

from __future__ import annotations

from typing import Literal

from pydantic import Field, StrictFloat

from policy.fact_schema import HandoverType, Quality
from server.api_models.common import ErrorCategory, Mode, StageName, _Model


class ParticipantIn(_Model):
    code: str = Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$")
    notes: str = Field("", max_length=2000)


class ParticipantView(_Model):
    id: int
    code: str
    notes: str
    created_at: float


class SessionIn(_Model):
    participant_code: str = Field(min_length=1, max_length=32, pattern=r"^[A-Za-z0-9_-]+$")  # created if new
    condition: Mode  # the study condition: the mode the session starts in
    robot_id: str = Field(min_length=1, max_length=64)
    notes: str = Field("", max_length=2000)


class StageView(_Model):
    name: str
    kind: Literal["task", "pause"]
    start_time_s: float
    end_time_s: float | None


class SessionView(_Model):
    id: int
    participant_code: str | None
    condition: str  # teleop / assist / auto, or "imported"
    robot_id: str
    model_version: str | None
    source: Literal["live", "import"]
    started_at: float
    ended_at: float | None
    stages: list[StageView]
    current_stage: StageView | None


class StageIn(_Model):
    name: StageName


class AnnotationIn(_Model):
    """One observer click: fields given replace those of the latest revision; a new revision is stored."""

    quality: Quality | None = None
    handover_type: HandoverType | None = None
    errors: list[ErrorCategory] | None = None
    notes: str | None = Field(None, max_length=4000)
    notes_time_s: StrictFloat | None = Field(None, ge=0, le=1e6)  # session time of the note (not a bool)


class AnnotationView(_Model):
    id: int
    session_id: int
    episode: int
    revision: int
    quality: Quality | None
    handover_type: HandoverType | None
    errors: list[ErrorCategory]
    notes: str
    notes_time_s: float | None
    author: str  # the observer's client id
    person: str | None = None  # the name the observer gave at login
    created_at: float


class EpisodeView(_Model):
    session_id: int
    number: int
    start_time_s: float
    end_time_s: float | None  # None while running
    handover_type: str | None
    otp: str | None
    length_s: float | None
    pause_work_s: float | None
    pause_storage_s: float | None
    mode: str | None = None  # autonomy mode in force when the episode started
    modes: str | None = None  # every mode in force during it, in order, joined by "+" (e.g. "teleop+assist")
    annotation: AnnotationView | None  # latest revision

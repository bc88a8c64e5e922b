"""REST: model versions registered in the study record, switching a robot's model, retraining jobs."""

from __future__ import annotations

from enum import Enum
from typing import Annotated, Literal

from pydantic import Field

from server.api_models.common import _Model


class ModelView(_Model):
    version: str
    parent: str | None
    path: str
    fingerprint: str
    participant: str | None = None  # participant code of a personalised version
    sessions: list[str] = Field(
        default_factory=list
    )  # what it learned from (its manifest's training sessions)
    created_at: float
    robots: list[str] = Field(default_factory=list)  # robot ids running this version now
    default: bool = False  # the version a newly found robot starts with (the `model_path` setting)
    in_use: bool  # a robot runs it, or it is the default


class ModelVersionIn(_Model):
    """Switch a robot's live policy to a registered version."""

    version: str = Field(min_length=1, max_length=64)


class ModelPathIn(_Model):
    """Switch a robot's live policy to a bundle folder on the server's disk (registered if new)."""

    path: str = Field(min_length=1, max_length=1024)


ModelSwapIn = ModelVersionIn | ModelPathIn  # exactly one of `version` or `path`


class RetrainIn(_Model):
    """What a retraining job learns from; every field may be omitted."""

    # ids, ranges ("3-7"), participant codes; None: every finished session with frames
    sessions: list[Annotated[str, Field(min_length=1, max_length=64)]] | None = Field(None, max_length=500)
    keep_bad: bool = False  # keep episodes the observer rated BAD (default: dropped)
    correction_weight: float = Field(2.0, ge=0, le=10)  # how many times each operator correction counts
    preset: Literal["fast", "paper"] = "fast"
    max_epochs: int | None = Field(None, ge=1, le=100)  # cap the preset's epochs (quick trials)
    base: str | None = Field(
        None, min_length=1, max_length=64
    )  # parent version; None: what the first robot runs
    seed: int = Field(0, ge=0, le=2**31)


class PersonaliseIn(_Model):
    """Personalise a model for one participant (`policy.personalise`, its default `PersonaliseConfig`)."""

    participant: str = Field(min_length=1, max_length=64)  # participant code
    # ids or ranges ("3-7") of that participant's sessions; None: all of them with recorded frames
    sessions: list[Annotated[str, Field(min_length=1, max_length=64)]] | None = Field(None, max_length=500)
    base: str | None = Field(
        None, min_length=1, max_length=64
    )  # the version adapted (the parent); None: what the first robot runs


class RetrainState(str, Enum):
    QUEUED = "queued"
    RUNNING = "running"
    DONE = "done"
    FAILED = "failed"


class RetrainJobView(_Model):
    job_id: str
    state: RetrainState
    stage: str  # what it is doing, e.g. "training transfer_start (2/4), epoch 3/10"
    progress: float  # 0..1
    kind: Literal["retrain", "personalise"] = "retrain"
    request: RetrainIn | PersonaliseIn
    participant: str | None = None  # a personalisation job's participant code
    base_version: str | None
    sessions: list[str]  # what it learned from ("db:<id>"), once read
    created_at: float
    started_at: float | None
    finished_at: float | None
    new_version: str | None  # when done: registered in `models`, ready for PUT /api/robots/{id}/model
    path: str | None  # the new bundle's folder
    error: str | None  # when failed: why

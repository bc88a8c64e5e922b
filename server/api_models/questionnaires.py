"""REST: questionnaire instruments, the open questionnaire on the participant's tablet, answers, the report."""

from __future__ import annotations

from typing import Annotated, Any, Literal

from pydantic import BeforeValidator, Field

from server.api_models.common import _Model


def _whole_number(value: object) -> object:
    """JSON's integer: 5 and 5.0, never "5" or true (a schema-valid 5.0 is not refused; a string is)."""
    if isinstance(value, bool | str):
        raise ValueError("must be a whole number")
    if isinstance(value, float) and value.is_integer():
        return int(value)
    return value


Whole = Annotated[int, BeforeValidator(_whole_number)]
Id = Annotated[str, Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9_-]+$")]


class ItemView(_Model):
    id: str
    text: str
    left: str  # semantic differential ends (empty for a statement item)
    right: str
    reverse: bool


class ScaleView(_Model):
    id: str
    title: str
    prompt: str
    points: int
    anchors: list[str]
    items: list[ItemView]


class InstrumentView(_Model):
    id: str
    title: str
    when: str  # before, stage, end
    scales: list[ScaleView]


class QuestionnaireOpenIn(_Model):
    session_id: Whole = Field(ge=1, le=2**53)
    # The stage the answers belong to: a task stage name, `before` or `end`; default: the session's
    # current task stage (the one before the Questionnaire pause), or `before` if none has started.
    stage: Literal["before", "Preparation", "Assembly", "Painting", "end"] | None = None
    # default: the instruments for the stage (docs/REPORT.md)
    instruments: list[Id] | None = Field(None, min_length=1, max_length=20)


class QuestionnaireView(_Model):
    open: bool
    session_id: int | None = None
    participant_code: str | None = None
    stage: str | None = None
    instruments: list[InstrumentView] = []
    answered: list[str] = []  # "instrument/scale" submitted while open
    opened_at: float | None = None
    held_robot: str | None = None  # the robot held while it is open


class AnswersIn(_Model):
    instrument: Id
    scale: Id
    values: dict[str, Whole] = Field(max_length=50)  # item id -> 1..points


class TableView(_Model):
    name: str
    title: str
    columns: list[str]
    rows: list[dict[str, Any]]


class ReportView(_Model):
    sessions: list[int]
    tables: list[TableView]
    plots: list[str]  # names for GET /api/report/plots/{name}.png

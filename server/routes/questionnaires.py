"""The questionnaire tablet: instruments, the open questionnaire, answers, the CSV export (docs/REPORT.md).

The operator opens a questionnaire for a session and stage: the session's robot is held (a HOLD recorded
as the operator's decision), auto mode is disarmed, and the Questionnaire pause stage starts; while it is
open RESUME, REVERSE, primitives, approvals and arming are refused (409). The participant's tablet (role
`participant`: nothing else is open to it) reads it and submits one scale at a time. Closing leaves the
robot held; the operator resumes it.
"""

from __future__ import annotations

import time
from typing import Annotated

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import Response
from pydantic import Field

from policy.vocabulary import Control, DecisionAction
from server import study
from server.api_models import Role, StageName
from server.api_models.questionnaires import AnswersIn, InstrumentView, QuestionnaireOpenIn, QuestionnaireView
from server.control import ActionError
from server.deps import AnyRole, Operator, RuntimeDep, _require
from server.hub_messages import announce_session
from server.instruments import instruments
from server.questionnaires import (
    OpenQuestionnaire,
    answers_csv,
    check_answers,
    check_instruments,
    default_instruments,
    store_answers,
)
from server.routes.sessions import CSV
from server.store import as_json

router = APIRouter(tags=["questionnaires"])
Tablet = Annotated[object, Depends(_require(Role.PARTICIPANT, Role.OPERATOR, Role.OBSERVER, Role.VIEWER))]
Answerer = Annotated[object, Depends(_require(Role.PARTICIPANT, Role.OPERATOR))]


def _open_one(request: Request) -> OpenQuestionnaire | None:
    return getattr(request.app.state, "questionnaire", None)


def _view(runtime, q: OpenQuestionnaire | None, held: str | None = None) -> QuestionnaireView:
    if q is None:
        return QuestionnaireView(open=False)
    code = runtime.read(lambda s: study.session_view(s, q.session_id)).participant_code
    return QuestionnaireView(
        open=True,
        session_id=q.session_id,
        participant_code=code,
        stage=q.stage,
        instruments=[InstrumentView(**i.as_dict()) for i in q.instruments()],
        answered=sorted(f"{i}/{s}" for i, s in q.answered),
        opened_at=q.opened_at,
        held_robot=held,
    )


def _held_robot(runtime, session_id: int) -> str | None:
    live = next((lv for lv in runtime.lives.values() if lv.session_id == session_id), None)
    return live.robot_id if live is not None else None


async def _hold(live, client_id: str) -> None:
    """Holding is stopping: like the e-stop it needs no lease, so the experimenter can open the questionnaire
    from the tablet while the console keeps control. Auto mode is disarmed; an e-stopped or lost robot is
    stopped already."""
    live.disarm_now("questionnaire", client_id)
    live.motion_paused_for = "a questionnaire is open"  # resume, primitives and arming wait for the close
    if live.estop.latched or not live.alive:
        return
    decision = live._decision(client_id, DecisionAction.HOLD)
    decision.details["reason"] = "questionnaire"
    await live._issue(Control.HOLD, None, decision)
    live._publish_robot()


def _answer_stage(session, asked: str | None) -> str:
    if asked is not None:
        return asked
    tasks = [st.name for st in session.stages if st.kind == "task"]
    return tasks[-1] if tasks else "before"


def _record(runtime, session_id: int, what: str, details: dict):
    time_s = runtime.session_time(session_id)
    return runtime.recorder.durable(
        lambda s: s.conn.execute(
            "INSERT INTO events (session_id, created_at, time_s, kind, details) VALUES (?, ?, ?, 'questionnaire', ?)",
            [session_id, time.time(), time_s, as_json({"what": what, **details})],
        )
    )


@router.get("/instruments", response_model=list[InstrumentView])
async def list_instruments(principal: Tablet) -> list[InstrumentView]:
    return [InstrumentView(**i.as_dict()) for i in instruments().values()]


@router.get("/questionnaires/current", response_model=QuestionnaireView)
async def current_questionnaire(
    request: Request, runtime: RuntimeDep, principal: Tablet
) -> QuestionnaireView:
    q = _open_one(request)
    return _view(runtime, q, _held_robot(runtime, q.session_id) if q else None)


@router.post("/questionnaires/open", response_model=QuestionnaireView)
async def open_questionnaire(
    body: QuestionnaireOpenIn, request: Request, runtime: RuntimeDep, principal: Operator
) -> QuestionnaireView:
    session = runtime.read(lambda s: study.session_view(s, body.session_id))  # 404 first
    if session.ended_at is not None:
        raise ActionError(409, f"session {body.session_id} has ended")
    stage = _answer_stage(session, body.stage)
    chosen = body.instruments if body.instruments is not None else default_instruments(stage)
    check_instruments(chosen)
    current = _open_one(request)
    if current is not None and current.session_id != body.session_id:
        raise ActionError(409, f"a questionnaire is open for session {current.session_id}: close it first")
    robot = _held_robot(runtime, body.session_id)
    if robot is not None:  # hold first: nothing moves beside a participant busy with the tablet
        await _hold(runtime.lives[robot], principal.client_id)
    if session.current_stage is None or session.current_stage.name != StageName.QUESTIONNAIRE.value:
        time_s = runtime.session_time(body.session_id)
        await runtime.recorder.durable(
            lambda s: study.advance_stage(s, body.session_id, StageName.QUESTIONNAIRE.value, time_s)
        )
        announce_session(runtime, body.session_id)
    q = OpenQuestionnaire(body.session_id, stage, list(chosen), time.time(), principal.client_id)
    request.app.state.questionnaire = q
    await _record(
        runtime, body.session_id, "open", {"stage": stage, "instruments": chosen, "by": principal.client_id}
    )
    return _view(runtime, q, robot)


@router.post("/questionnaires/answers", response_model=QuestionnaireView)
async def submit_answers(
    body: AnswersIn, request: Request, runtime: RuntimeDep, principal: Answerer
) -> QuestionnaireView:
    q = _open_one(request)
    if q is None:
        raise ActionError(409, "no questionnaire is open")
    if body.instrument not in q.instrument_ids:
        raise ActionError(409, f"instrument {body.instrument!r} is not part of the open questionnaire")
    check_answers(body.instrument, body.scale, body.values)
    author = str(principal.client_id)
    await runtime.recorder.durable(
        lambda s: store_answers(s, q, body.instrument, body.scale, body.values, author)
    )
    q.answered.add((body.instrument, body.scale))
    return _view(runtime, q, _held_robot(runtime, q.session_id))


@router.post("/questionnaires/close", response_model=QuestionnaireView)
async def close_questionnaire(
    request: Request, runtime: RuntimeDep, principal: Operator
) -> QuestionnaireView:
    q = _open_one(request)
    if q is None:
        raise ActionError(409, "no questionnaire is open")
    request.app.state.questionnaire = None
    robot = _held_robot(runtime, q.session_id)
    if robot is not None:  # the robot stays held; the operator may resume it now
        runtime.lives[robot].motion_paused_for = None
    await _record(
        runtime,
        q.session_id,
        "close",
        {"stage": q.stage, "answered": sorted(f"{i}/{s}" for i, s in q.answered), "by": principal.client_id},
    )
    return QuestionnaireView(open=False, session_id=q.session_id, stage=q.stage)


@router.get("/questionnaires/export.csv", response_class=Response, responses=CSV)
async def export_answers(
    runtime: RuntimeDep,
    principal: AnyRole,
    # ids in SQLite INTEGER range (a larger one is a 422, not an OverflowError deep in the query)
    sessions: Annotated[list[Annotated[int, Field(ge=1, le=2**53)]] | None, Query(max_length=200)] = None,
) -> Response:
    await runtime.recorder.durable(lambda s: None)  # everything queued so far is in the file
    text = runtime.read(lambda s: answers_csv(s, sessions))
    return Response(
        text,
        media_type="text/csv",
        headers={"Content-Disposition": 'attachment; filename="questionnaires.csv"'},
    )

"""Participants, sessions, stages, episodes, annotations, proposals and decisions of a session, exports."""

from fastapi import APIRouter
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response

from server import study
from server.actions import act
from server.api_models import (
    AnnotateMsg,
    AnnotationIn,
    AnnotationView,
    DecisionView,
    EpisodeView,
    ParticipantIn,
    ParticipantView,
    ProposalView,
    SessionIn,
    SessionView,
    StageIn,
)
from server.deps import AnyRole, EpisodeNo, Operator, RuntimeDep, SessionId, may
from server.hub_messages import announce_session

router = APIRouter(tags=["sessions"])
CSV = {200: {"content": {"text/csv": {}}, "description": "CSV file"}}


async def _session_rights(runtime, session_id: int, client_id: str) -> None:
    """Stage and end of a live session need its robot's lease (a watching operator cannot change them)."""
    live = next((lv for lv in runtime.lives.values() if lv.session_id == session_id), None)
    if live is not None:
        await live.session_rights(client_id)


@router.get("/participants", response_model=list[ParticipantView])
async def list_participants(runtime: RuntimeDep, principal: AnyRole) -> list[ParticipantView]:
    return runtime.read(study.participants)


@router.post("/participants", response_model=ParticipantView, status_code=201)
async def create_participant(
    body: ParticipantIn, runtime: RuntimeDep, principal: Operator
) -> ParticipantView:
    return await runtime.recorder.durable(lambda s: study.create_participant(s, body.code, body.notes))


@router.get("/sessions", response_model=list[SessionView])
async def list_sessions(runtime: RuntimeDep, principal: AnyRole, active: bool = False) -> list[SessionView]:
    return runtime.read(lambda s: study.sessions(s, active_only=active))


@router.post("/sessions", response_model=SessionView, status_code=201)
async def create_session(body: SessionIn, runtime: RuntimeDep, principal: Operator) -> SessionView:
    live = runtime.lives.get(body.robot_id)
    if live is not None:  # a session change is a change to the robot: the lease, and never while latched
        await live.session_rights(principal.client_id, "starting a session")
    session_id = await runtime.open_session(
        body.participant_code, body.condition.value, body.robot_id, body.notes
    )
    return announce_session(runtime, session_id)


@router.get("/sessions/{session_id}", response_model=SessionView)
async def get_session(session_id: SessionId, runtime: RuntimeDep, principal: AnyRole) -> SessionView:
    return runtime.read(lambda s: study.session_view(s, session_id))


@router.post("/sessions/{session_id}/stage", response_model=SessionView)
async def advance_stage(
    session_id: SessionId, body: StageIn, runtime: RuntimeDep, principal: Operator
) -> SessionView:
    runtime.read(lambda s: study.session_view(s, session_id))  # 404 first
    await _session_rights(runtime, session_id, principal.client_id)
    time_s = runtime.session_time(session_id)
    await runtime.recorder.durable(lambda s: study.advance_stage(s, session_id, body.name.value, time_s))
    return announce_session(runtime, session_id)


@router.post("/sessions/{session_id}/end", response_model=SessionView)
async def end_session(session_id: SessionId, runtime: RuntimeDep, principal: Operator) -> SessionView:
    runtime.read(lambda s: study.session_view(s, session_id))
    await _session_rights(runtime, session_id, principal.client_id)
    await runtime.end_session(session_id)
    return announce_session(runtime, session_id)


@router.get("/sessions/{session_id}/episodes", response_model=list[EpisodeView])
async def list_episodes(session_id: SessionId, runtime: RuntimeDep, principal: AnyRole) -> list[EpisodeView]:
    runtime.read(lambda s: study.session_view(s, session_id))
    return runtime.read(lambda s: study.episodes(s, [session_id]))


@router.get("/sessions/{session_id}/proposals", response_model=list[ProposalView])
async def list_proposals(
    session_id: SessionId, runtime: RuntimeDep, principal: AnyRole
) -> list[ProposalView]:
    runtime.read(lambda s: study.session_view(s, session_id))
    return runtime.read(lambda s: study.proposals(s, session_id))


@router.get("/sessions/{session_id}/decisions", response_model=list[DecisionView])
async def list_decisions(
    session_id: SessionId, runtime: RuntimeDep, principal: AnyRole
) -> list[DecisionView]:
    runtime.read(lambda s: study.session_view(s, session_id))
    return runtime.read(lambda s: study.decisions(s, session_id))


@router.get("/sessions/{session_id}/episodes/{episode}/annotations", response_model=list[AnnotationView])
async def annotation_history(
    session_id: SessionId, episode: EpisodeNo, runtime: RuntimeDep, principal: AnyRole
) -> list[AnnotationView]:
    return runtime.read(lambda s: study.annotation_history(s, session_id, episode))


@router.post(
    "/sessions/{session_id}/episodes/{episode}/annotations", response_model=AnnotationView, status_code=201
)
async def annotate(
    session_id: SessionId,
    episode: EpisodeNo,
    body: AnnotationIn,
    runtime: RuntimeDep,
    principal: may("annotate"),
) -> AnnotationView:
    return await act(runtime, principal, AnnotateMsg(session_id=session_id, episode=episode, update=body))


@router.get("/sessions/{session_id}/export/fact.csv", response_class=Response, responses=CSV)
async def export_fact(session_id: SessionId, runtime: RuntimeDep, principal: AnyRole) -> Response:
    from server.corrections import fact_csv_text

    await runtime.recorder.durable(lambda s: None)  # everything queued so far is in the file
    text = await run_in_threadpool(fact_csv_text, runtime.settings.database, session_id)
    return Response(
        text,
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="session{session_id}.csv"'},
    )


@router.get("/sessions/{session_id}/export/corrections.csv", response_class=Response, responses=CSV)
async def export_corrections(session_id: SessionId, runtime: RuntimeDep, principal: AnyRole) -> Response:
    from server.corrections import corrections_csv_text

    runtime.read(lambda s: study.session_view(s, session_id))
    await runtime.recorder.durable(lambda s: None)  # everything queued so far is in the file
    text = await run_in_threadpool(corrections_csv_text, runtime.settings.database, session_id)
    return Response(
        text,
        media_type="text/csv",
        headers={"Content-Disposition": f'attachment; filename="session{session_id}-corrections.csv"'},
    )

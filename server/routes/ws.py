"""`/ws`: one WebSocket per browser client - the snapshot, then every live message; actions and pings in."""

from __future__ import annotations

import asyncio
import json
import logging

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from pydantic import ValidationError

from robot_bridge.primitives import Control
from server.api_models import CLIENT_ADAPTER, CLIENT_MESSAGE_ROLES, ActionResult, PongMsg, ResultMsg, Role
from server.control import ActionError
from server.deps import caller_of, client_id_or_default
from server.hub_messages import announce_annotation, snapshot
from server.people import clean_person

log = logging.getLogger(__name__)
router = APIRouter()
CLOSE_BAD_TOKEN, CLOSE_BAD_ORIGIN, CLOSE_WRONG_ROLE = 4401, 4403, 4403
# The participant's tablet sees only its questionnaire: the live stream (robot, policy, other people's
# labels) is for the study team.
WEBSOCKET_ROLES = frozenset({Role.OPERATOR, Role.OBSERVER, Role.VIEWER})


@router.websocket("/ws")
async def websocket_endpoint(
    websocket: WebSocket, token: str | None = None, client_id: str | None = None, person: str | None = None
) -> None:
    runtime = websocket.app.state.runtime
    origin = websocket.headers.get("origin")
    allowed = set(runtime.settings.allowed_origins) | set(runtime.settings.own_origins(runtime.port))
    role = runtime.tokens.role_of(token)
    await websocket.accept()
    if origin is not None and origin not in allowed:  # browsers always send Origin; scripts may omit it
        await websocket.close(code=CLOSE_BAD_ORIGIN, reason=f"origin {origin} not allowed")
        return
    if role is None:
        await websocket.close(code=CLOSE_BAD_TOKEN, reason="missing or unknown token")
        return
    if role not in WEBSOCKET_ROLES:
        await websocket.close(code=CLOSE_WRONG_ROLE, reason=f"the {role.value} role has no live stream")
        return
    cid = caller_of(token, client_id_or_default(client_id, role))  # the lease binds id + credential
    runtime.people.note(cid, clean_person(person))  # the name given at login (server/people.py)
    client = runtime.hub.add(cid, role)
    runtime.hub.send_to(client, snapshot(runtime, role, cid, websocket.url.hostname))
    sender = asyncio.get_running_loop().create_task(_send_forever(websocket, client))
    try:
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                break
            if message.get("text") is None:  # binary frames are not part of the API
                reply = ResultMsg(
                    request_id=None, ok=False, status=422, detail="send JSON text messages, not binary"
                )
            else:
                reply = await handle_client_message(runtime, role, cid, message["text"])
            runtime.hub.send_to(client, reply)
    except WebSocketDisconnect:
        pass
    finally:
        runtime.hub.remove(client)
        sender.cancel()


async def _send_forever(websocket: WebSocket, client) -> None:
    try:
        while True:
            await websocket.send_text(await client.next_text())
    except (WebSocketDisconnect, RuntimeError, asyncio.CancelledError):
        pass


async def handle_client_message(runtime, role: Role, client_id: str, text: str):
    """One client message -> a pong or a result; never raises (a bad message must not close the socket)."""
    request_id = None
    try:
        request_id = json.loads(text).get("request_id") if text.lstrip().startswith("{") else None
    except (json.JSONDecodeError, AttributeError):
        pass
    try:
        message = CLIENT_ADAPTER.validate_json(text)
    except ValidationError as exc:
        problems = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors()[:3])
        return ResultMsg(
            request_id=request_id if isinstance(request_id, str) else None,
            ok=False,
            status=422,
            detail=problems,
        )
    if role not in CLIENT_MESSAGE_ROLES[message.type]:
        return ResultMsg(
            request_id=message.request_id,
            ok=False,
            status=403,
            detail=f"{message.type} needs the {' or '.join(r.value for r in CLIENT_MESSAGE_ROLES[message.type])} role",
        )
    if message.type == "ping":
        return PongMsg(id=message.id, client_time=message.client_time)
    try:
        result = await _act(runtime, client_id, message)
    except ActionError as exc:
        return ResultMsg(request_id=message.request_id, ok=False, status=exc.status, detail=exc.detail)
    except Exception:
        log.exception("WebSocket action %s failed", message.type)
        return ResultMsg(
            request_id=message.request_id, ok=False, status=500, detail="internal error (logged)"
        )
    return ResultMsg(request_id=message.request_id, ok=True, detail=result.detail, decision_id=result.decision_id,
                     command_id=result.command_id)  # fmt: skip


async def _act(runtime, client_id: str, m) -> ActionResult:
    if m.type == "annotate":
        view = await announce_annotation(runtime, m.session_id, m.episode, m.update, client_id)
        return ActionResult(detail=f"annotation revision {view.revision}")
    if m.type in ("approve", "reject"):
        live = next(
            (
                lv
                for lv in runtime.lives.values()
                if lv.proposal is not None and lv.proposal.id == m.proposal_id
            ),
            None,
        )
        if live is None:
            raise ActionError(409, f"proposal {m.proposal_id} is not current")
        if m.type == "approve":
            return await live.approve(client_id, m.proposal_id, m.otp)
        return await live.reject(client_id, m.proposal_id)
    live = runtime.live(m.robot_id)
    if m.type == "veto":
        return await live.veto(client_id)
    if m.type == "control":
        return await live.control(client_id, Control(m.control))
    if m.type == "manual":
        return await live.manual(client_id, m.primitive, m.otp)
    if m.type == "estop":
        return await live.estop_now(client_id)
    if m.type == "estop_reset":
        return await live.reset_estop(client_id)
    if m.type == "set_mode":
        await live.set_mode(client_id, m.mode)
        return ActionResult(detail=f"mode {m.mode.value}")
    if m.type == "arm":
        await (live.arm(client_id) if m.armed else live.disarm(client_id))
        return ActionResult(detail="armed" if m.armed else "disarmed")
    if m.type == "lease":
        await live.acquire_lease(client_id, m.take_over)
        return ActionResult(detail=f"lease held by {client_id}")
    raise ActionError(422, f"unknown message type {m.type}")

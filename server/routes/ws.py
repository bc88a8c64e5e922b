"""`/ws`: one WebSocket per browser client - the snapshot, then every live message; pings and actions in
(an action goes through `server.actions.act`, as its REST route does: same roles, same errors)."""

from __future__ import annotations

import asyncio
import json
import logging

from fastapi import APIRouter, WebSocket, WebSocketDisconnect
from pydantic import ValidationError

from server.actions import act
from server.api_models import CLIENT_ADAPTER, ActionResult, AnnotationView, PongMsg, ResultMsg, Role
from server.control import ActionError
from server.deps import Principal, caller_of, client_id_or_default
from server.hub_messages import snapshot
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
    if message.type == "ping":  # every role with a live stream may ping
        return PongMsg(id=message.id, client_time=message.client_time)
    try:
        result = await act(runtime, Principal(role, client_id), message)  # as the REST routes: one path
        if isinstance(result, AnnotationView):
            result = ActionResult(detail=f"annotation revision {result.revision}")
    except ActionError as exc:
        return ResultMsg(request_id=message.request_id, ok=False, status=exc.status, detail=exc.detail)
    except Exception:
        log.exception("WebSocket action %s failed", message.type)
        return ResultMsg(
            request_id=message.request_id, ok=False, status=500, detail="internal error (logged)"
        )
    return ResultMsg(
        request_id=message.request_id,
        ok=True,
        detail=result.detail,
        decision_id=result.decision_id,
        command_id=result.command_id,
    )

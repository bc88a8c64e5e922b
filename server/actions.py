"""Every operator action on a robot, and the observer's labels, one path: `act(runtime, principal, action)`.

An action is a pydantic model with a `type` (the WebSocket's client messages, server/api_models/ws_client.py,
and the REST-only `SetPolicyAction`, `SetModelAction` and `ReleaseLeaseAction` below). `act` checks the
caller's role against `ACTION_ROLES` (the one role table: the REST routes' dependencies, `server.deps.may`,
read it too), finds the robot or the proposal's owner and runs the LiveSession's action
(server/live_actions.py). The REST routes (server/routes/robots.py, proposals.py, models.py, sessions.py)
and the WebSocket's action messages (server/routes/ws.py) both call it, so a rule or an error is the same
on both: an unknown robot or proposal is 404, a proposal that is no longer current 409.

Managing the study record (participants, sessions and their stages, questionnaires, retraining jobs) has
REST routes only; they need the operator role and, for a live robot's session, its lease
(`LiveSession.session_rights`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal, get_args

from policy.vocabulary import Control
from server.api_models import ActionResult, AnnotationView, ClientMessage, ModelSwapIn, ModelVersionIn, Role
from server.api_models.common import _Model
from server.control import ActionError
from server.hub_messages import announce_annotation

if TYPE_CHECKING:
    from server.deps import Principal
    from server.live import LiveSession
    from server.server_runtime import ServerRuntime


class SetPolicyAction(_Model):
    """PUT /api/robots/{id}/policy: new thresholds and vote window for the robot's runner."""

    type: Literal["set_policy"] = "set_policy"
    robot_id: str
    thresholds: dict[str, list[float]] | None = None
    vote_window_s: float | None = None


class SetModelAction(_Model):
    """PUT /api/robots/{id}/model: hot swap to a registered version or a bundle folder on the server."""

    type: Literal["set_model"] = "set_model"
    robot_id: str
    swap: ModelSwapIn


class ReleaseLeaseAction(_Model):
    """DELETE /api/robots/{id}/lease."""

    type: Literal["release_lease"] = "release_lease"
    robot_id: str


_OPERATOR_ONLY = (
    "approve",
    "reject",
    "veto",
    "control",
    "manual",
    "estop",
    "estop_reset",
    "set_mode",
    "arm",
    "lease",
    "release_lease",
    "set_policy",
    "set_model",
)
# Every action and the roles that may do it.
ACTION_ROLES: dict[str, tuple[Role, ...]] = {
    "annotate": (Role.OBSERVER, Role.OPERATOR),
    **{kind: (Role.OPERATOR,) for kind in _OPERATOR_ONLY},
}
# The actions a WebSocket client may send (every client message but `ping`).
WEBSOCKET_ACTIONS = frozenset(
    get_args(m.model_fields["type"].annotation)[0] for m in get_args(get_args(ClientMessage)[0])
) - {"ping"}


def current_owner(runtime: ServerRuntime, proposal_id: str) -> LiveSession | None:
    """The LiveSession whose current proposal this is, if any."""
    return next(
        (lv for lv in runtime.lives.values() if lv.proposal is not None and lv.proposal.id == proposal_id),
        None,
    )


def proposal_owner(runtime: ServerRuntime, proposal_id: str) -> LiveSession:
    """The LiveSession whose current proposal this is: 404 if no proposal has this id, 409 if it is not current."""
    live = current_owner(runtime, proposal_id)
    if live is not None:
        return live
    from server import study

    runtime.read(lambda s: study.proposal(s, proposal_id))  # 404 if unknown
    raise ActionError(409, f"proposal {proposal_id} is no longer current")


def check_role(principal: Principal, kind: str) -> None:
    roles = ACTION_ROLES.get(kind)
    if roles is None:
        raise ActionError(422, f"unknown action {kind}")
    if principal.role not in roles:
        raise ActionError(403, f"{kind} needs the {' or '.join(r.value for r in roles)} role")


async def act(runtime: ServerRuntime, principal: Principal, action) -> ActionResult | AnnotationView:
    """Do `action` for `principal` (role, client id): an `ActionResult`, or for `annotate` the new label's
    `AnnotationView`; raises `ActionError` (HTTP status + reason)."""
    check_role(principal, action.type)
    cid, kind = principal.client_id, action.type
    if kind == "annotate":  # the new label itself, for POST .../annotations (201 with the view)
        return await announce_annotation(runtime, action.session_id, action.episode, action.update, cid)
    if kind == "approve":
        return await proposal_owner(runtime, action.proposal_id).approve(cid, action.proposal_id, action.otp)
    if kind == "reject":
        return await proposal_owner(runtime, action.proposal_id).reject(cid, action.proposal_id)
    live = runtime.live(action.robot_id)
    if kind == "veto":
        return await live.veto(cid)
    if kind == "control":
        return await live.control(cid, Control(action.control))
    if kind == "manual":
        return await live.manual(cid, action.primitive, action.otp)
    if kind == "estop":
        return await live.estop_now(cid)
    if kind == "estop_reset":
        return await live.reset_estop(cid)
    if kind == "set_mode":
        await live.set_mode(cid, action.mode)
        return ActionResult(detail=f"mode {action.mode.value}")
    if kind == "arm":
        await (live.arm(cid) if action.armed else live.disarm(cid))
        return ActionResult(detail="armed" if action.armed else "disarmed")
    if kind == "lease":
        await live.acquire_lease(cid, action.take_over)
        return ActionResult(detail=f"lease held by {cid}")
    if kind == "release_lease":
        await live.release_lease(cid)
        return ActionResult(detail="lease released")
    if kind == "set_policy":
        view = await live.set_policy(cid, action.thresholds, action.vote_window_s)
        return ActionResult(detail=f"policy of model {view.model_version}")
    if kind == "set_model":
        view = await _swap_model(runtime, live, cid, action.swap)
        return ActionResult(detail=f"model {view.model_version}")
    raise ActionError(422, f"unknown action {kind}")


async def _swap_model(runtime: ServerRuntime, live: LiveSession, cid: str, swap: ModelSwapIn):
    """Load the bundle (off the event loop), register it, hot swap; every refusal before a file is read."""
    from pathlib import Path

    from fastapi.concurrency import run_in_threadpool

    from policy.bundle import MANIFEST_FILE, WEIGHTS_FILE, BundleError
    from server.hot_swap import HotSwapError, ensure_swappable, load_for_swap
    from server.model_store import registered_path
    from server.training_data import register_model

    live.refuse_if_latched("switching the model")  # latched means latched: 409 before anything else
    try:
        ensure_swappable(live)  # 409 before any file is read
    except HotSwapError as exc:
        raise ActionError(409, str(exc)) from None
    version = swap.version if isinstance(swap, ModelVersionIn) else None
    path = runtime.read(lambda s: registered_path(s, version)) if version else Path(swap.path)
    if not all((path / name).is_file() for name in (MANIFEST_FILE, WEIGHTS_FILE)):
        raise ActionError(
            404, f"no model bundle at {path} on the server (needs {MANIFEST_FILE} and {WEIGHTS_FILE})"
        )
    try:
        bundle = await run_in_threadpool(load_for_swap, path)  # npz + hash checks: off the event loop
    except BundleError as exc:
        raise ActionError(422, f"cannot use that model: {exc}") from None
    if version and bundle.version != version:
        raise ActionError(409, f"{path} now holds version {bundle.version}, not the registered {version}")
    await runtime.recorder.durable(lambda s: register_model(s, bundle))  # a no-op if already registered
    return await live.set_model(cid, bundle)

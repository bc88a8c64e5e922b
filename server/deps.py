"""FastAPI dependencies as `Annotated` aliases: the runtime, and the caller's role and client id."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, Header, HTTPException, Path, Request
from fastapi.security import HTTPAuthorizationCredentials, HTTPBearer

from server.api_models import Role
from server.auth import hash_token
from server.control import Caller
from server.people import clean_person
from server.server_runtime import ServerRuntime

_bearer = HTTPBearer(auto_error=False, description="A role token from the login URL the server printed.")


@dataclass(frozen=True)
class Principal:
    role: Role
    client_id: str
    person: str | None = None  # the name given at login (server/people.py)


def get_runtime(request: Request) -> ServerRuntime:
    return request.app.state.runtime


RuntimeDep = Annotated[ServerRuntime, Depends(get_runtime)]


def client_id_or_default(client_id: str | None, role: Role) -> str:
    if client_id:
        cleaned = "".join(ch for ch in client_id if ch.isalnum() or ch in "-_.")[:64]
        if cleaned:
            return cleaned
    return f"anon-{role.value}"


def _principal(
    runtime: RuntimeDep,
    credentials: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)],
    x_client_id: Annotated[
        str | None, Header(description="The browser tab's id; the control lease belongs to it.")
    ] = None,
    x_person: Annotated[
        str | None,
        Header(
            description="The caller's name (URL-encoded), recorded with decisions, labels, leases, e-stops."
        ),
    ] = None,
) -> Principal:
    token = credentials.credentials if credentials else None
    role = runtime.tokens.role_of(token)
    if role is None:
        detail = "missing token: send 'Authorization: Bearer <token>'" if not token else "unknown token"
        raise HTTPException(401, detail, headers={"WWW-Authenticate": "Bearer"})
    principal = Principal(
        role, caller_of(token, client_id_or_default(x_client_id, role)), clean_person(x_person)
    )
    runtime.people.note(principal.client_id, principal.person)
    return principal


def caller_of(token: str, client_id: str) -> Caller:
    """The client id bound to the credential it came with: the lease needs both (server/control.py)."""
    return Caller(client_id, hash_token(token)[:16])


def _require(*roles: Role):
    def check(principal: Annotated[Principal, Depends(_principal)]) -> Principal:
        if principal.role not in roles:
            allowed = " or ".join(r.value for r in roles)
            raise HTTPException(403, f"this needs the {allowed} role; your token is {principal.role.value}")
        return principal

    return check


def may(action: str):
    """The caller, if their role may do `action` (`server.actions.ACTION_ROLES`, the WebSocket's table too):
    checked before the body is read, so a wrong role is a 403 whatever it sent."""
    from server.actions import ACTION_ROLES

    return Annotated[Principal, Depends(_require(*ACTION_ROLES[action]))]


AnyRole = Annotated[Principal, Depends(_require(Role.OPERATOR, Role.OBSERVER, Role.VIEWER))]
Operator = Annotated[Principal, Depends(_require(Role.OPERATOR))]

# Path parameters, bounded so a huge number is a 422, not an SQLite overflow.
SessionId = Annotated[int, Path(ge=1, le=2**53, description="session id")]
EpisodeNo = Annotated[int, Path(ge=0, le=10**6, description="FACT episode number")]
RobotId = Annotated[str, Path(min_length=1, max_length=64, description="robot id")]
ProposalId = Annotated[str, Path(min_length=1, max_length=64, description="proposal id")]
JobId = Annotated[str, Path(min_length=1, max_length=64, description="retraining job id")]

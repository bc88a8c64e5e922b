"""Health (no token), who am I, the live configuration."""

from fastapi import APIRouter, Request

from server.api_models import ConfigView, ErrorView, HealthView, MeView
from server.deps import AnyRole, RuntimeDep

router = APIRouter(tags=["health"])
AUTH_ERRORS = {code: {"model": ErrorView} for code in (401, 403)}


@router.get("/health", response_model=HealthView)
async def health(runtime: RuntimeDep) -> HealthView:
    return HealthView(**runtime.health())


@router.get("/me", response_model=MeView, responses=AUTH_ERRORS)
async def me(principal: AnyRole) -> MeView:
    return MeView(role=principal.role)


@router.get("/config", response_model=ConfigView, responses=AUTH_ERRORS)
async def config(request: Request, runtime: RuntimeDep, principal: AnyRole) -> ConfigView:
    return runtime.config_view(request.url.hostname)

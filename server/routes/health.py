"""Health (no token), who am I, the live configuration, model versions."""

from fastapi import APIRouter, Request

from server.api_models import ConfigView, ErrorView, HealthView, MeView, ModelView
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


@router.get("/models", response_model=list[ModelView], responses=AUTH_ERRORS)
async def models(runtime: RuntimeDep, principal: AnyRole) -> list[ModelView]:
    in_use = runtime.policies.model_version if runtime.policies else None
    rows = runtime.read(lambda s: s.db.execute(
        "SELECT version, parent, path, fingerprint, created_at FROM models ORDER BY created_at").fetchall())
    return [ModelView(version=v, parent=p, path=path, fingerprint=f, created_at=c, in_use=v == in_use)
            for v, p, path, f, c in rows]

"""All REST routers and the WebSocket, collected in one place (docs/API.md lists them)."""

from fastapi import APIRouter

from server.api_models import ErrorView
from server.api_models.common import UNPROCESSABLE
from server.routes import cameras, health, models, proposals, questionnaires, report, robots, sessions, ws

ERRORS = {**{code: {"model": ErrorView} for code in (401, 403, 404, 409)}, **UNPROCESSABLE}

api_router = APIRouter(prefix="/api")
api_router.include_router(health.router)
api_router.include_router(sessions.router, responses=ERRORS)
api_router.include_router(robots.router, responses=ERRORS)
api_router.include_router(cameras.router, responses=ERRORS)
api_router.include_router(proposals.router, responses=ERRORS)
api_router.include_router(models.router, responses=ERRORS)
api_router.include_router(questionnaires.router, responses=ERRORS)
api_router.include_router(report.router, responses=ERRORS)
ws_router = ws.router

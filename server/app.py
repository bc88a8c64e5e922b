"""`create_app(settings)`: the FastAPI application; no import-time state, one ServerRuntime per app."""

from __future__ import annotations

from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException

from server import __version__
from server.api_docs import add_api_docs
from server.control import ActionError
from server.http_errors import MethodAwareFallback, http_error
from server.routes import api_router, ws_router
from server.server_runtime import ServerRuntime
from server.settings import Settings
from server.store import StoreError
from server.web_security import SecurityHeaders


def create_app(
    settings: Settings, rotate_tokens: bool = False, runtime: ServerRuntime | None = None
) -> FastAPI:
    runtime = runtime or ServerRuntime(settings, rotate_tokens=rotate_tokens)

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        await runtime.start()
        try:
            yield
        finally:
            await runtime.stop()

    app = FastAPI(
        title="handover-console",
        version=__version__,
        lifespan=lifespan,
        docs_url=None,
        redoc_url=None,
        description="Shared-autonomy console for robot-human handover studies. See docs/API.md.",
    )
    app.state.runtime = runtime
    app.add_middleware(SecurityHeaders, scene_port=lambda: runtime.scene.port if runtime.scene else None)
    app.add_exception_handler(StarletteHTTPException, http_error)

    @app.exception_handler(ActionError)
    async def action_error(request: Request, exc: ActionError) -> JSONResponse:
        return JSONResponse({"detail": exc.detail}, status_code=exc.status)

    @app.exception_handler(StoreError)
    async def store_error(request: Request, exc: StoreError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=404)

    app.include_router(api_router)
    app.include_router(ws_router)
    add_api_docs(app)  # /docs, offline
    if settings.web_dir.is_dir():
        web = StaticFiles(directory=settings.web_dir, html=True)
        app.mount("/", MethodAwareFallback(app.openapi, web), name="web")
    return app

"""`create_app(settings)`: the FastAPI application; no import-time state, one ServerRuntime per app."""

from __future__ import annotations

from contextlib import asynccontextmanager

from fastapi import FastAPI, Request
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles

from server import __version__
from server.control import ActionError
from server.routes import api_router, ws_router
from server.runtime import ServerRuntime
from server.settings import Settings
from server.store import StoreError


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
        title="handover-console", version=__version__, lifespan=lifespan,
        description="Shared-autonomy console for robot-human handover studies. See docs/API.md.",
    )  # fmt: skip
    app.state.runtime = runtime

    @app.exception_handler(ActionError)
    async def action_error(request: Request, exc: ActionError) -> JSONResponse:
        return JSONResponse({"detail": exc.detail}, status_code=exc.status)

    @app.exception_handler(StoreError)
    async def store_error(request: Request, exc: StoreError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=404)

    app.include_router(api_router)
    app.include_router(ws_router)
    if settings.web_dir.is_dir():
        app.mount("/", StaticFiles(directory=settings.web_dir, html=True), name="web")
    return app

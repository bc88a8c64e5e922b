"""`/docs`: Swagger UI served from the server itself (labs run offline; FastAPI's default loads it from a CDN).

The Swagger UI assets come from the `fastapi-offline` wheel (its `static/`
folder; only the files, not its app factory). The page has no inline script,
so it runs under the same Content-Security-Policy as the console. `/redoc` is
off; `/openapi.json` stays.
"""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from fastapi import FastAPI
from fastapi.responses import HTMLResponse, Response
from fastapi.staticfiles import StaticFiles

ASSETS_URL = "/docs/assets"
PAGE = """<!doctype html>
<html lang="en">
<head>
  <meta charset="utf-8">
  <title>{title} - API</title>
  <link rel="icon" href="{assets}/favicon.png">
  <link rel="stylesheet" href="{assets}/swagger-ui.css">
</head>
<body>
  <div id="swagger-ui"></div>
  <script src="{assets}/swagger-ui-bundle.js"></script>
  <script src="/docs/init.js"></script>
</body>
</html>
"""
INIT_JS = """window.ui = SwaggerUIBundle({
  url: "/openapi.json", dom_id: "#swagger-ui", layout: "BaseLayout", deepLinking: true,
  presets: [SwaggerUIBundle.presets.apis, SwaggerUIBundle.SwaggerUIStandalonePreset],
  validatorUrl: null,  // the default validator badge is an external image
});
"""


def swagger_assets() -> Path:
    return Path(str(files("fastapi_offline") / "static"))


def add_api_docs(app: FastAPI) -> None:
    """Mount the assets and the two routes; call before the catch-all static mount at `/`."""
    app.mount(ASSETS_URL, StaticFiles(directory=swagger_assets()), name="docs-assets")
    page = PAGE.format(title=app.title, assets=ASSETS_URL)

    @app.get("/docs", include_in_schema=False)
    async def docs_page() -> HTMLResponse:
        return HTMLResponse(page)

    @app.get("/docs/init.js", include_in_schema=False)
    async def docs_init() -> Response:
        return Response(INIT_JS, media_type="text/javascript")

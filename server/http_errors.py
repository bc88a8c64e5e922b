"""HTTP answers the framework gets wrong for us, made to match the OpenAPI document.

- The pages are a static mount at `/`, which matches every path. A method a
  route does not serve (OPTIONS on a POST-only route, say) would reach it and
  get StaticFiles' 405 with `Allow: GET, HEAD`. `MethodAwareFallback` answers
  405 with the methods the path really has, and a JSON 404 for any other `/api/` path.
- A body that is not UTF-8 made FastAPI answer an undocumented 400 ("There was
  an error parsing the body"); it is a 422 like any other malformed JSON.
"""

from __future__ import annotations

import re
from collections.abc import Callable

from fastapi import Request
from fastapi.exception_handlers import http_exception_handler
from fastapi.responses import JSONResponse, Response
from starlette.exceptions import HTTPException as StarletteHTTPException

HTTP_METHODS = {"get", "put", "post", "delete", "patch", "options", "head", "trace"}


class MethodAwareFallback:
    """ASGI app mounted at `/` after the routes: 405 with the documented `Allow` for an API path, else `static`.

    The methods come from the OpenAPI document (what clients and Schemathesis are told), read once.
    """

    def __init__(self, openapi: Callable[[], dict], static):
        self.openapi = openapi
        self.static = static
        self._paths: list[tuple[re.Pattern, set[str]]] | None = None

    def allowed(self, path: str) -> str | None:
        """`Allow` for `path`: the methods of every documented path it matches (a literal and a templated
        path can both match one URL), or None if it matches none."""
        if self._paths is None:
            self._paths = []
            for template, operations in self.openapi().get("paths", {}).items():
                pattern = re.sub(r"\\\{[^}]*\\\}", "[^/]+", re.escape(template))
                methods = {m.upper() for m in operations if m in HTTP_METHODS}
                methods |= {"HEAD"} if "GET" in methods else set()
                self._paths.append((re.compile(pattern + "$"), methods))
        methods = set().union(*(m for pattern, m in self._paths if pattern.match(path)))
        return ", ".join(sorted(methods)) or None

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http" and scope["path"].startswith("/api/"):
            allow = self.allowed(scope["path"])
            if allow:
                detail = f"method {scope['method']} not allowed here; allowed: {allow}"
                response = JSONResponse({"detail": detail}, 405, headers={"Allow": allow})
            else:
                response = JSONResponse(
                    {"detail": f"no API route {scope['path']} (docs/API.md lists them)"}, 404
                )
            return await response(scope, receive, send)
        await self.static(scope, receive, send)


async def http_error(request: Request, exc: StarletteHTTPException) -> Response:
    cause = exc.__cause__
    if exc.status_code == 400 and isinstance(cause, UnicodeDecodeError):
        msg = (
            f"the request body is not UTF-8 (byte 0x{cause.object[cause.start]:02x} at offset {cause.start})"
        )
        return JSONResponse({"detail": [{"type": "json_invalid", "loc": ["body"], "msg": msg}]}, 422)
    return await http_exception_handler(request, exc)

"""docs/API.md lists every setting, REST route and WebSocket message; docs/DATA.md every corrections column."""

from __future__ import annotations

import re
from pathlib import Path
from typing import get_args

from server.api_models import ClientMessage, ServerMessage
from server.corrections import CORRECTION_COLUMNS
from server.settings import Settings

ROOT = Path(__file__).resolve().parents[2]
API = (ROOT / "docs/API.md").read_text()


def test_every_setting_is_documented():
    for name in Settings.model_fields:
        assert f"`{name}`" in API, name


def test_every_route_is_documented(tmp_path):
    from server.app import create_app

    app = create_app(
        Settings(database=tmp_path / "x.db", zenoh_enabled=False, scene_enabled=False, policy="constant")
    )
    documented = set(re.findall(r"^\| (GET|POST|PUT|DELETE) \| (\S+) \|", API, re.M))
    for path, ops in app.openapi()["paths"].items():
        for method in ops:
            assert (
                method.upper(),
                path.replace("{robot_id}", "{rid}")
                .replace("{session_id}", "{sid}")
                .replace("{proposal_id}", "{pid}")
                .replace("{episode}", "{n}"),
            ) in documented, (method, path)


def test_every_websocket_message_is_documented():
    for union in (ServerMessage, ClientMessage):
        for cls in get_args(get_args(union)[0]):
            kind = cls.model_fields["type"].default
            assert f"`{kind}" in API, kind


def test_every_corrections_column_is_documented():
    data = (ROOT / "docs/DATA.md").read_text()
    for column in CORRECTION_COLUMNS:
        assert f"`{column}`" in data, column

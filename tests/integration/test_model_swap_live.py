"""Hot swap mid-session end to end: a real server process running the shipped model, a sim bridge over Zenoh,
`PUT /api/robots/{id}/model` while the robot waits at the storage desk; later predictions rows carry the new
version, the swap is a `model_swap` event and every console gets the robot's new version."""

from __future__ import annotations

import json
import sqlite3

import pytest

from policy.bundle import load_bundle
from tests.integration.bridge_rig import wait_until
from tests.integration.server_rig import ServerProcess, SimBridge, WsClient
from tests.learning.bundles import eager_bundle

pytestmark = pytest.mark.integration


def _rows(server: ServerProcess, sql: str, params=()) -> list[tuple]:
    with sqlite3.connect(server.db) as conn:
        return conn.execute(sql, params).fetchall()


@pytest.mark.slow
def test_put_model_mid_session_changes_the_version_on_later_predictions(tmp_path):
    server = ServerProcess(tmp_path, policy="bundle", telemetry_flush_s=0.05)
    bridge = SimBridge("swap1", server.zenoh_endpoint)
    ws = None
    try:
        server.wait_robot("swap1")
        ws = WsClient(server)
        r = server.post(
            "/api/sessions", {"participant_code": "P-swap", "condition": "assist", "robot_id": "swap1"}
        )
        assert r.status_code == 201, r.text
        sid = r.json()["id"]
        old = server.robot("swap1")["model_version"]

        def versions() -> list[str]:  # the model version of every prediction row of the session, in order
            return [
                v
                for (v,) in _rows(
                    server, "SELECT model_version FROM predictions WHERE session_id = ? ORDER BY id", [sid]
                )
            ]

        wait_until(lambda: len(versions()) >= 10, 15, "predictions with the shipped model", poll=0.05)

        new = load_bundle(eager_bundle(tmp_path / "eager", seed=5))
        r = server.put("/api/robots/swap1/model", {"path": str(new.path)})
        assert r.status_code == 200, r.text
        assert r.json()["model_version"] == new.version
        ws.wait(
            lambda m: (
                m["type"] == "robot"
                and m["robot"]["robot_id"] == "swap1"
                and m["robot"]["model_version"] == new.version
            ),
            what="the robot message with the new version",
        )
        wait_until(
            lambda: versions().count(new.version) >= 10, 15, "predictions with the new model", poll=0.05
        )

        recorded = versions()
        first_new = recorded.index(new.version)
        assert (
            first_new >= 10
            and set(recorded[:first_new]) == {old}
            and set(recorded[first_new:]) == {new.version}
        )
        (details,) = [
            json.loads(d)
            for (d,) in _rows(
                server, "SELECT details FROM events WHERE kind = 'model_swap' AND session_id = ?", [sid]
            )
        ]
        assert (details["old_version"], details["new_version"], details["robot_id"]) == (
            old,
            new.version,
            "swap1",
        )
        models = {m["version"]: m for m in server.get("/api/models").json()}
        assert models[new.version]["robots"] == ["swap1"] and models[old]["robots"] == []
    finally:
        if ws is not None:
            ws.close()
        bridge.stop()
        server.stop()

"""Model versions over the API: listing, hot swap by path and by version, the errors a user can hit, retraining
and personalisation jobs.

An in-process server (real HTTP, real SQLite file) whose robot `r1` runs the
shipped default bundle through a real `PolicyRunner`; a second one with the
scripted constant policy for what it refuses.
"""

from __future__ import annotations

import json
import sqlite3
import time

import httpx
import pytest

from policy.bundle import MANIFEST_FILE, load_bundle
from server.fact_io import ensure_participant
from server.store import open_store
from tests.learning.bundles import eager_bundle
from tests.learning.test_training_data import _live_session
from tests.server.api_rig import TOKENS, InProcessServer


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("models")
    store = open_store(tmp / "api.db")  # a small study record: two recorded assist sessions with decisions
    _live_session(store, "p1", 1)
    _live_session(store, "p2", 2)
    ensure_participant(store, "p3")  # signed up, nothing recorded yet
    store.close()
    server = InProcessServer(tmp, policy="bundle")  # the left-open sessions are ended at start-up
    yield server
    server.stop()


@pytest.fixture(scope="module")
def http(server):
    with httpx.Client(base_url=server.base, timeout=10, headers=server.headers("operator")) as client:
        yield client


def _models(http) -> dict[str, dict]:
    return {m["version"]: m for m in http.get("/api/models").json()}


def _events(server, kind: str) -> list[dict]:
    server.runtime.recorder.flush()
    with sqlite3.connect(server.settings.database) as conn:
        return [
            json.loads(d)
            for (d,) in conn.execute("SELECT details FROM events WHERE kind = ? ORDER BY id", [kind])
        ]


def _wait_job(http, job_id: str, timeout: float = 60.0) -> tuple[dict, list[float]]:
    seen: list[float] = []
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        job = http.get(f"/api/models/retrain/{job_id}").json()
        seen.append(job["progress"])
        if job["state"] in ("done", "failed"):
            return job, seen
        time.sleep(0.1)
    raise AssertionError(f"retraining job {job_id} did not finish in {timeout} s: {job}")


def test_models_lists_the_default_version_and_the_robot_running_it(server, http):
    default = server.runtime.policies.model_version
    models = _models(http)
    assert models[default]["default"] and models[default]["in_use"] and models[default]["robots"] == ["r1"]
    assert http.get("/api/robots/r1").json()["model_version"] == default
    assert http.get("/api/models", headers=server.headers("viewer")).status_code == 200  # any role reads


def test_swap_by_path_then_back_by_version_is_recorded_and_announced(server, http, tmp_path):
    from websockets.sync.client import connect

    default = server.runtime.policies.model_version
    other = load_bundle(eager_bundle(tmp_path / "eager", seed=3))
    with connect(f"ws://127.0.0.1:{server.runtime.port}/ws?token={TOKENS['viewer']}&client_id=v1") as ws:
        assert json.loads(ws.recv(timeout=5))["type"] == "snapshot"
        r = http.put("/api/robots/r1/model", json={"path": str(other.path)})
        assert r.status_code == 200, r.text
        assert r.json()["model_version"] == other.version
        versions = []  # robot messages in order (taking the free lease comes first)
        while other.version not in versions:
            message = json.loads(ws.recv(timeout=5))  # every console hears of the swap
            if message["type"] == "robot":
                versions.append(message["robot"]["model_version"])
    models = _models(http)
    assert models[other.version]["robots"] == ["r1"] and models[other.version]["path"] == str(other.path)
    assert models[default]["robots"] == [] and models[default]["in_use"]  # still the default for new robots
    assert server.live.policy.bundle.version == other.version

    r = http.put("/api/robots/r1/model", json={"version": default})
    assert r.status_code == 200 and r.json()["model_version"] == default
    swaps = _events(server, "model_swap")[-2:]
    assert [(e["old_version"], e["new_version"], e["by"]) for e in swaps] == [
        (default, other.version, "tab1"),
        (other.version, default, "tab1"),
    ]


def test_swap_errors_name_the_problem(server, http, tmp_path):
    r = http.put("/api/robots/nope/model", json={"version": "hc-x"})
    assert r.status_code == 404 and "no robot 'nope'" in r.json()["detail"]
    r = http.put("/api/robots/r1/model", json={"version": "hc-unknown"})
    assert r.status_code == 404 and "no model version 'hc-unknown' is registered" in r.json()["detail"]
    r = http.put("/api/robots/r1/model", json={"path": str(tmp_path / "missing")})
    assert r.status_code == 404 and "no model bundle at" in r.json()["detail"]
    broken = eager_bundle(tmp_path / "broken")
    manifest = json.loads((broken / MANIFEST_FILE).read_text())
    manifest["seed"] = 99  # edited by hand: its version id no longer matches
    (broken / MANIFEST_FILE).write_text(json.dumps(manifest))
    r = http.put("/api/robots/r1/model", json={"path": str(broken)})
    assert r.status_code == 422 and "does not match version id" in r.json()["detail"]
    r = http.put("/api/robots/r1/model", json={"version": "a", "path": "b"})
    assert r.status_code == 422  # one or the other
    r = http.put("/api/robots/r1/model", json={"path": str(broken)}, headers=server.headers("observer"))
    assert r.status_code == 403
    assert server.live.model_version == server.runtime.policies.model_version  # nothing changed


@pytest.mark.slow
def test_retrain_job_learns_from_the_finished_sessions_and_registers_a_child(server, http):
    default = server.runtime.policies.model_version
    r = http.post("/api/models/retrain", json={"max_epochs": 1})
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["state"] in ("queued", "running") and job["base_version"] == default
    again = http.post("/api/models/retrain", json={})
    assert again.status_code == 409 and "one job at a time" in again.json()["detail"]
    assert http.post("/api/models/retrain", json={}, headers=server.headers("viewer")).status_code == 403

    job, progress = _wait_job(http, job["job_id"])
    assert job["state"] == "done", job
    assert job["sessions"] == ["db:1", "db:2"] and job["progress"] == 1.0
    assert progress == sorted(progress)  # never goes backwards
    new = _models(http)[job["new_version"]]
    assert new["parent"] == default and new["sessions"] == ["db:1", "db:2"]
    assert new["path"] == job["path"] and str(server.settings.database.parent / "models") in job["path"]
    manifest = load_bundle(job["path"]).manifest
    assert (
        manifest.parent_version == default
        and manifest.training_data["label_sources"]["otp"]["otp_change"] > 0
    )
    # The new version can be deployed at once.
    r = http.put("/api/robots/r1/model", json={"version": job["new_version"]})
    assert r.status_code == 200 and r.json()["model_version"] == job["new_version"]
    assert [j["job_id"] for j in http.get("/api/models/retrain").json()] == [job["job_id"]]
    assert http.get("/api/models/retrain/nope").status_code == 404


def test_personalise_job_adapts_to_one_participant_and_registers_a_child(server, http):
    running = http.get("/api/robots/r1").json()["model_version"]  # the retrained version, swapped in above
    r = http.post("/api/models/personalise", json={"participant": "p1"})
    assert r.status_code == 202, r.text
    job = r.json()
    assert job["kind"] == "personalise" and job["participant"] == "p1" and job["base_version"] == running
    again = http.post("/api/models/retrain", json={})  # one worker for both kinds
    assert again.status_code == 409 and f"personalisation job {job['job_id']}" in again.json()["detail"]
    observer = server.headers("observer")
    assert (
        http.post("/api/models/personalise", json={"participant": "p1"}, headers=observer).status_code == 403
    )

    job, _ = _wait_job(http, job["job_id"])
    assert job["state"] == "done", job
    assert job["sessions"] == ["db:1"] and job["progress"] == 1.0  # p1's session only
    new = _models(http)[job["new_version"]]
    assert new["parent"] == running and new["participant"] == "p1" and new["sessions"] == ["db:1"]
    assert str(server.settings.database.parent / "models" / "personalise-") in job["path"]
    manifest = load_bundle(job["path"]).manifest
    data = manifest.training_data
    assert manifest.parent_version == running
    assert (data["kind"], data["participant"], data["base_version"]) == ("personalised", "p1", running)
    assert data["adaptation"]["otp"]["samples"] > 0 and "epochs" in data["adaptation"]["otp"]  # adapted on p1
    assert "POST /api/models/personalise" in manifest.command
    assert http.get("/api/robots/r1").json()["model_version"] == running  # the job never swaps
    assert job["job_id"] in [j["job_id"] for j in http.get("/api/models/retrain").json()]


def test_personalise_errors_name_the_problem(server, http):
    r = http.post("/api/models/personalise", json={"participant": "p9"})
    assert r.status_code == 404 and "no participant 'p9'" in r.json()["detail"]
    r = http.post("/api/models/personalise", json={"participant": "p1", "base": "hc-never"})
    assert r.status_code == 404 and "hc-never" in r.json()["detail"]
    assert http.post("/api/models/personalise", json={}).status_code == 422  # the participant is required

    r = http.post("/api/models/personalise", json={"participant": "p3"})
    assert r.status_code == 202, r.text
    job, _ = _wait_job(http, r.json()["job_id"])
    assert job["state"] == "failed" and "participant 'p3' has no finished episode" in job["error"]
    r = http.post("/api/models/personalise", json={"participant": "p1", "sessions": ["2"]})
    job, _ = _wait_job(http, r.json()["job_id"])
    assert job["state"] == "failed" and job["error"] == "session(s) 2 are not sessions of participant 'p1'"
    assert job["new_version"] is None


def test_retrain_with_an_unknown_base_is_refused(server, http):
    r = http.post("/api/models/retrain", json={"base": "hc-never"})
    assert r.status_code == 404 and "hc-never" in r.json()["detail"]


@pytest.fixture(scope="module")
def scripted(tmp_path_factory):
    server = InProcessServer(tmp_path_factory.mktemp("scripted"))  # constant policy, empty study record
    yield server
    server.stop()


def test_scripted_policy_cannot_swap_and_an_empty_record_fails_the_job(scripted, tmp_path):
    with httpx.Client(base_url=scripted.base, timeout=10, headers=scripted.headers("operator")) as http:
        r = http.put("/api/robots/r1/model", json={"path": str(eager_bundle(tmp_path / "b"))})
        assert r.status_code == 409 and "ConstantPolicy" in r.json()["detail"]
        assert scripted.live.lease.holder is None  # a refused swap changes nothing

        r = http.post("/api/models/retrain", json={})
        assert r.status_code == 202 and r.json()["base_version"] is None
        job, _ = _wait_job(http, r.json()["job_id"], timeout=20)
        assert job["state"] == "failed" and "no finished session with recorded frames" in job["error"]
        assert job["new_version"] is None and job["finished_at"] is not None
        assert http.get("/api/health").status_code == 200  # the server carries on
        r = http.post(
            "/api/models/retrain", json={"sessions": ["p9"]}
        )  # a failed job does not block the next
        job, _ = _wait_job(http, r.json()["job_id"], timeout=20)
        assert job["state"] == "failed" and job["error"].startswith("no session or participant 'p9'")
        r = http.post("/api/models/personalise", json={"participant": "p9"})
        assert r.status_code == 404 and "no participant 'p9'" in r.json()["detail"]

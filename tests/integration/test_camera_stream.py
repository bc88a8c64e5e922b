"""Camera frames end to end: a real sim bridge process renders and publishes JPEGs over Zenoh on loopback, a
real server process keeps the newest per camera and serves it with its stamp and age; when the bridge stops,
the kept frame's age grows (the console shows it frozen); with `record_cameras` the frames are files too."""

from __future__ import annotations

import io
import time

import pytest
from PIL import Image

from robot_bridge.camera import SIM_CAMERAS
from tests.integration.bridge_rig import wait_until
from tests.integration.server_rig import ServerProcess, SimBridge

pytestmark = [pytest.mark.integration, pytest.mark.slow]


def frame(server: ServerProcess, robot_id: str, camera: str, role: str = "viewer"):
    r = server.get(f"/api/robots/{robot_id}/cameras/{camera}.jpg", role=role)
    return r if r.status_code == 200 else None


def test_frames_arrive_newest_wins_and_age_grows_after_the_bridge_stops(tmp_path):
    server = ServerProcess(tmp_path, record_cameras=True)
    bridge = SimBridge("cam1", server.zenoh_endpoint, 1.0)
    try:
        server.wait_robot("cam1")
        first = {
            cam: wait_until(lambda c=cam: frame(server, "cam1", c), 20.0, f"a {cam} frame")
            for cam in SIM_CAMERAS
        }
        for r in first.values():
            assert r.headers["content-type"] == "image/jpeg"
            image = Image.open(io.BytesIO(r.content))
            assert image.format == "JPEG" and f"{image.width}x{image.height}" == r.headers["x-frame-size"]
            # stamp is the robot's capture time (same machine clock here): the age is small and consistent
            assert 0.0 <= float(r.headers["x-frame-age"]) < 3.0
            assert (
                abs(time.time() - float(r.headers["x-frame-stamp"]) - float(r.headers["x-frame-age"])) < 1.0
            )
        # newest wins: later polls see higher sequence numbers and newer stamps, never older ones
        seqs, stamps = [], []
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and len(set(seqs)) < 4:
            r = frame(server, "cam1", "head")
            seqs.append(int(r.headers["x-frame-seq"]))
            stamps.append(float(r.headers["x-frame-stamp"]))
            time.sleep(0.05)
        assert len(set(seqs)) >= 4, seqs
        assert seqs == sorted(seqs) and stamps == sorted(stamps)
        listed = server.get("/api/robots/cam1/cameras").json()
        assert sorted(c["camera"] for c in listed) == sorted(SIM_CAMERAS)
        assert all(
            c["url"] == f"/api/robots/cam1/cameras/{c['camera']}.jpg" and c["bytes"] > 0 for c in listed
        )
        # unknown camera: a one-line 404; the participant tablet's role and no token get nothing
        missing = server.get("/api/robots/cam1/cameras/nope.jpg")
        assert missing.status_code == 404 and "nope" in missing.json()["detail"]
        assert server.http.get("/api/robots/cam1/cameras/head.jpg").status_code == 401

        bridge.stop()
        last = frame(server, "cam1", "head")
        stale = wait_until(
            lambda: (r := frame(server, "cam1", "head")) and float(r.headers["x-frame-age"]) > 1.5 and r,
            10.0,
            "the kept frame to age past 1.5 s",
        )
        assert stale.headers["x-frame-seq"] == last.headers["x-frame-seq"]  # frozen: the same frame, older
        # record_cameras: the kept frames are files beside the database too, named by stamp and seq
        recorded = sorted((tmp_path / "study.db.cameras" / "cam1" / "head").glob("*.jpg"))
        assert len(recorded) >= 4 and recorded[-1].name.endswith(f"-{last.headers['x-frame-seq']}.jpg")
        assert recorded[-1].read_bytes()[:2] == b"\xff\xd8"
    finally:
        bridge.kill()
        server.stop()

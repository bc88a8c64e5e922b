"""The server's camera cache: newest wins, malformed or mislabelled frames are counted and dropped, bounded."""

from __future__ import annotations

from robot_bridge.protocol import CameraFrame, camera_key
from server.cameras import MAX_CAMERAS, CameraCache

JPEG = b"\xff\xd8\xff\xe0body\xff\xd9"


def payload(camera="head", seq=0, stamp=100.0) -> bytes:
    return CameraFrame(camera, seq, stamp, 320, 240, JPEG).to_bytes()


def test_newest_wins_by_stamp():
    cache = CameraCache(clock=lambda: 200.0)
    key = camera_key("fetch1", "head")
    assert cache.put(key, payload(seq=1, stamp=101.0))
    assert not cache.put(key, payload(seq=0, stamp=100.0))  # late, older frame: dropped
    assert cache.put(key, payload(seq=0, stamp=102.0))  # a restarted bridge (seq 0) with a newer stamp
    kept = cache.get("fetch1", "head")
    assert kept.frame.stamp == 102.0 and kept.received_at == 200.0 and cache.dropped_older == 1
    assert [s.frame.camera for s in cache.cameras("fetch1")] == ["head"] and cache.cameras("other") == []


def test_malformed_and_mislabelled_frames_are_counted():
    cache = CameraCache()
    assert not cache.put(camera_key("fetch1", "head"), b"not a frame")
    assert not cache.put(camera_key("fetch1", "room"), payload("head"))  # name and key disagree
    assert not cache.put("elsewhere/camera/head", payload())
    assert cache.malformed == 3 and cache.get("fetch1", "head") is None


def test_bounded():
    cache = CameraCache()
    for i in range(MAX_CAMERAS + 5):
        cache.put(camera_key(f"r{i}", "head"), payload())
    assert sum(len(cache.cameras(f"r{i}")) for i in range(MAX_CAMERAS + 5)) == MAX_CAMERAS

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


def test_recording_is_off_by_default_and_writes_private_files_when_on(tmp_path):
    import stat

    from server.settings import Settings

    assert Settings().record_cameras is False
    plain = CameraCache()
    assert (
        plain.put(camera_key("fetch1", "head"), payload())
        and plain.record_dir is None
        and plain.recorded == 0
    )
    plain.close()

    folder = tmp_path / "study.db.cameras"
    cache = CameraCache(record_dir=folder)
    for seq, stamp in ((0, 100.0), (1, 100.25)):
        assert cache.put(camera_key("fetch1", "head"), payload(seq=seq, stamp=stamp))
    assert not cache.put(
        camera_key("fetch1", "head"), payload(seq=9, stamp=50.0)
    )  # older: neither kept nor recorded
    cache.close()
    files = sorted((folder / "fetch1" / "head").iterdir())
    assert [f.name for f in files] == ["100.000000-0.jpg", "100.250000-1.jpg"]
    assert all(f.read_bytes() == JPEG and stat.S_IMODE(f.stat().st_mode) == 0o600 for f in files)
    assert cache.recorded == 2 and cache.record_dropped == 0

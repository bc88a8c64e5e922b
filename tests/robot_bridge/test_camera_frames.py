"""Camera frames: the binary layout round-trips, bad frames are refused with a named reason; the sim draws JPEGs."""

from __future__ import annotations

import pytest

from robot_bridge import protocol as p
from robot_bridge.camera import SIM_CAMERAS, CameraPublisher, SimCameras
from robot_bridge.sim.backend import SimBackend

JPEG = b"\xff\xd8\xff\xe0fake-jpeg-body\xff\xd9"


def frame(**changes) -> p.CameraFrame:
    values = dict(camera="head", seq=7, stamp=1700000000.25, width=320, height=240, data=JPEG)
    return p.CameraFrame(**{**values, **changes})


def test_round_trip_and_layout():
    payload = frame().to_bytes()
    assert payload[:2] == b"HC" and len(payload) == p.CAMERA_HEADER_SIZE + len("head") + len(JPEG)
    assert p.CameraFrame.from_bytes(payload) == frame()


def test_keys():
    assert p.camera_key("fetch1", "room") == "handover/v1/robot/fetch1/camera/room"
    assert p.robot_id_from_key(p.camera_key("fetch1", "room")) == "fetch1"
    with pytest.raises(ValueError, match="camera name"):
        p.camera_key("fetch1", "a/b")


@pytest.mark.parametrize(
    ("mutate", "reason"),
    [
        (lambda b: b[:10], "camera: size"),
        (lambda b: b"XX" + b[2:], "camera: magic"),
        (lambda b: b[:2] + b"\x09" + b[3:], "camera: version"),
        (lambda b: b[:3] + b"\x05" + b[4:], "camera: encoding"),
        (lambda b: b[:4] + b"\x00\x00" + b[6:], "camera: shape"),
        (lambda b: b[:32] + b"h?ad" + b[36:], "camera: name"),
        (lambda b: b[:36] + b"GIF89a", "camera: not_jpeg"),
        (lambda b: b + b"\x00" * p.CAMERA_MAX_BYTES, "camera: too_large"),
    ],
)
def test_bad_frames_are_refused_with_a_reason(mutate, reason):
    with pytest.raises(p.ProtocolError) as caught:
        p.CameraFrame.from_bytes(mutate(frame().to_bytes()))
    assert caught.value.reason == reason and "\n" not in str(caught.value)


def test_non_finite_stamp_is_refused():
    with pytest.raises(p.ProtocolError, match="finite"):
        p.CameraFrame.from_bytes(frame(stamp=float("nan")).to_bytes())


def test_sim_cameras_draw_jpegs_and_the_publisher_numbers_them():
    from PIL import Image

    backend = SimBackend.create(seed=3)
    backend.step(2.0)
    sent: list[tuple[str, bytes]] = []
    publisher = CameraPublisher(backend.camera_source(lock=None), lambda cam, data: sent.append((cam, data)))
    assert publisher.publish_once() == 2 and publisher.publish_once() == 2
    frames = [p.CameraFrame.from_bytes(data) for _, data in sent]
    assert [f.camera for f in frames] == [*SIM_CAMERAS, *SIM_CAMERAS]
    assert [f.seq for f in frames] == [0, 0, 1, 1]
    import io

    image = Image.open(io.BytesIO(frames[0].data))
    assert image.format == "JPEG" and image.size == (frames[0].width, frames[0].height)
    assert all(len(f.data) < 30_000 for f in frames)  # small frames
    # the head camera shows the skeleton: it differs from an empty drawing
    cams = SimCameras(backend.world)
    robot, pose, t = cams.snapshot()
    assert (
        cams.render("head", (robot, pose, t)).tobytes() != cams.render("head", (robot, pose * 0, t)).tobytes()
    )


def test_publisher_rate_is_checked():
    with pytest.raises(ValueError, match="camera rate"):
        CameraPublisher(lambda: [], lambda c, d: None, rate_hz=0.0)


def test_jpeg_size_reads_the_start_of_frame():
    from PIL import Image

    from robot_bridge.camera import encode_jpeg, jpeg_size

    assert jpeg_size(encode_jpeg(Image.new("RGB", (123, 45)))) == (123, 45)
    assert jpeg_size(b"GIF89a....") is None and jpeg_size(b"\xff\xd8\xff") is None


def test_ros_config_cameras_are_checked():
    from robot_bridge.ros.config import FETCH_CAMERAS, RosConfig, RosConfigError

    assert (
        RosConfig().cameras == FETCH_CAMERAS
        and FETCH_CAMERAS["head"] == "/head_camera/rgb/image_rect_color/compressed"
    )
    assert RosConfig.from_dict({"cameras": {}}).cameras == {}
    for bad, match in (({"a/b": "/t"}, "name"), ({"head": "relative"}, "absolute"), ("x", "table")):
        with pytest.raises(RosConfigError, match=match):
            RosConfig.from_dict({"cameras": bad})


def test_ros_channel_keeps_the_newest_jpeg_per_camera_and_gives_it_once():
    import base64

    from robot_bridge.ros.channel import AdapterProcess
    from robot_bridge.ros.config import RosConfig

    channel = AdapterProcess(RosConfig())
    b64 = base64.b64encode(JPEG).decode()
    channel._on_camera({"c": "head", "s": 1.0, "f": "jpeg", "d": b64})
    channel._on_camera({"c": "head", "s": 2.0, "f": "rgb8; jpeg compressed bgr8", "d": b64})
    channel._on_camera({"c": "room", "s": 1.5, "f": "png", "d": b64})  # not JPEG: dropped
    channel._on_camera({"c": "room", "s": 1.5, "f": "jpeg", "d": "!!not base64"})  # dropped
    assert channel.camera_frames() == [("head", 2.0, JPEG)]
    assert channel.camera_frames() == []  # taken

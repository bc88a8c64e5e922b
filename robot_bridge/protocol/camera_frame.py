"""The binary camera frame: one compressed (JPEG) image of one robot camera behind a 32-byte header.

Camera frames are a view for the wizard, never a safety input (docs/PROTOCOL.md "Camera frames").
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Literal

from robot_bridge.protocol.base import PROTOCOL_VERSION, ProtocolError

CAMERA_MAGIC = b"HC"
# Header, little-endian: magic(2s) version(B) encoding(B) width(H) height(H) name_len(B) 7 reserved
# bytes, seq(Q) stamp(d); then the camera name (UTF-8 ASCII, name_len bytes), then the compressed image.
CAMERA_HEADER = struct.Struct("<2sBBHHB7xQd")
CAMERA_HEADER_SIZE = CAMERA_HEADER.size  # 32
CAMERA_ENCODINGS = {1: "jpeg"}
CAMERA_MAX_BYTES = 2 * 1024 * 1024  # a frame larger than this is refused unread
CAMERA_NAME_MAX = 32
# Camera frames are a view for the wizard, never a safety input: publishers use congestion control DROP
# and the lowest priority, so a congested link drops frames before it delays pose, state or commands.

assert CAMERA_HEADER_SIZE == 32


def check_camera_name(camera: str) -> str:
    """A camera name is 1-32 characters of `[A-Za-z0-9_-]` (it is a key chunk and a URL path segment)."""
    if not (
        isinstance(camera, str)
        and 1 <= len(camera) <= CAMERA_NAME_MAX
        and all(ch.isascii() and (ch.isalnum() or ch in "-_") for ch in camera)
    ):
        raise ValueError(f"camera name {camera!r} must be 1-{CAMERA_NAME_MAX} characters of A-Z a-z 0-9 _ -")
    return camera


@dataclass(frozen=True)
class CameraFrame:
    """robot -> server on `camera_key`: one compressed image of one camera.

    Binary, little-endian, 32-byte header, the camera name, then the image bytes (see docs/PROTOCOL.md):
    offset 0 magic "HC", 2 version u8, 3 encoding u8 (1 JPEG), 4 width u16, 6 height u16,
    8 name length u8, 9-15 reserved (0), 16 seq u64, 24 stamp f64 (robot wall clock at capture), 32 name.
    """

    camera: str
    seq: int
    stamp: float
    width: int
    height: int
    data: bytes  # the compressed image
    encoding: Literal["jpeg"] = "jpeg"

    def to_bytes(self) -> bytes:
        name = check_camera_name(self.camera).encode()
        code = next(c for c, e in CAMERA_ENCODINGS.items() if e == self.encoding)
        header = CAMERA_HEADER.pack(
            CAMERA_MAGIC, PROTOCOL_VERSION, code, self.width, self.height, len(name), self.seq, self.stamp
        )
        return header + name + bytes(self.data)

    @classmethod
    def from_bytes(cls, payload: bytes) -> CameraFrame:
        def bad(text: str, reason: str) -> ProtocolError:
            return ProtocolError(f"camera frame: {text}", f"camera: {reason}")

        if len(payload) > CAMERA_MAX_BYTES:
            raise bad(f"{len(payload)} bytes exceeds {CAMERA_MAX_BYTES}", "too_large")
        if len(payload) < CAMERA_HEADER_SIZE:
            raise bad(f"{len(payload)} bytes, shorter than the {CAMERA_HEADER_SIZE}-byte header", "size")
        magic, version, code, width, height, name_len, seq, stamp = CAMERA_HEADER.unpack_from(payload)
        if magic != CAMERA_MAGIC:
            raise bad(f"magic {magic!r}, expected {CAMERA_MAGIC!r}", "magic")
        if version != PROTOCOL_VERSION:
            raise bad(f"protocol version {version}, this side speaks {PROTOCOL_VERSION}", "version")
        if code not in CAMERA_ENCODINGS:
            raise bad(f"encoding code {code}, expected 1 (JPEG)", "encoding")
        if not (0 < width and 0 < height):
            raise bad(f"size {width} x {height} must be positive", "shape")
        if not math.isfinite(stamp):
            raise bad(f"stamp {stamp} must be finite", "time")
        end = CAMERA_HEADER_SIZE + name_len
        try:
            camera = check_camera_name(payload[CAMERA_HEADER_SIZE:end].decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            raise bad(
                f"camera name {payload[CAMERA_HEADER_SIZE:end]!r} is not a valid name", "name"
            ) from None
        data = bytes(payload[end:])
        if not data.startswith(b"\xff\xd8"):  # the JPEG start-of-image marker
            raise bad(f"{len(data)} image bytes that do not start a JPEG (FF D8)", "not_jpeg")
        return cls(camera, seq, stamp, width, height, data, CAMERA_ENCODINGS[code])  # type: ignore[arg-type]

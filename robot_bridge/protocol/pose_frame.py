"""The binary pose frame: the participant's 25 keypoints behind a fixed 32-byte little-endian header.

Pose frames are the bulk of the traffic, so they are not JSON (docs/PROTOCOL.md "Pose frames").
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from typing import Literal

import numpy as np

from policy.keypoints import NUM_KEYPOINTS, VALUES_PER_KEYPOINT
from robot_bridge.protocol.base import PROTOCOL_VERSION, ProtocolError

POSE_MAGIC = b"HP"
# Header, little-endian: magic(2s) version(B) dtype(B) keypoints(H) values_per_keypoint(B)
# flags(B) seq(Q) stamp(d) t(d); then keypoints x values float32/float64, row-major.
POSE_HEADER = struct.Struct("<2sBBHBBQdd")
POSE_HEADER_SIZE = POSE_HEADER.size  # 32
POSE_DTYPE_CODES = {1: np.dtype("<f4"), 2: np.dtype("<f8")}
POSE_FLAG_DETECTED = 0x01  # a participant was detected; otherwise the values are zeros
POSE_VALUES = NUM_KEYPOINTS * VALUES_PER_KEYPOINT
POSE_FRAME_SIZES = {
    code: POSE_HEADER_SIZE + POSE_VALUES * dt.itemsize for code, dt in POSE_DTYPE_CODES.items()
}

assert POSE_HEADER_SIZE == 32


@dataclass(frozen=True)
class PoseFrame:
    """robot -> server on `pose_key`: the participant's 25 keypoints x (x, y, z, confidence).

    Binary, little-endian, 32-byte header then the values (see docs/PROTOCOL.md):
    offset 0 magic "HP", 2 version u8, 3 dtype u8 (1 float32, 2 float64),
    4 keypoints u16 (25), 6 values per keypoint u8 (4), 7 flags u8 (bit 0 detected),
    8 seq u64, 16 stamp f64 (robot wall clock), 24 t f64 (backend time), 32 values.
    """

    seq: int
    stamp: float
    t: float
    keypoints: np.ndarray  # (25, 4) float64 (float32 frames are widened on decode)
    detected: bool = True

    def to_bytes(self, dtype: Literal["float32", "float64"] = "float64") -> bytes:
        code = 1 if dtype == "float32" else 2
        values = np.asarray(self.keypoints, dtype=POSE_DTYPE_CODES[code])
        if values.shape != (NUM_KEYPOINTS, VALUES_PER_KEYPOINT):
            raise ValueError(f"pose keypoints have shape {values.shape}, expected (25, 4)")
        flags = POSE_FLAG_DETECTED if self.detected else 0
        header = POSE_HEADER.pack(
            POSE_MAGIC,
            PROTOCOL_VERSION,
            code,
            NUM_KEYPOINTS,
            VALUES_PER_KEYPOINT,
            flags,
            self.seq,
            self.stamp,
            self.t,
        )
        return header + values.tobytes(order="C")

    @classmethod
    def from_bytes(cls, payload: bytes) -> PoseFrame:
        if len(payload) < POSE_HEADER_SIZE:
            raise ProtocolError(
                f"pose frame: {len(payload)} bytes, shorter than the {POSE_HEADER_SIZE}-byte header",
                "pose: size",
            )
        magic, version, code, keypoints, per_kp, flags, seq, stamp, t = POSE_HEADER.unpack_from(payload)
        if magic != POSE_MAGIC:
            raise ProtocolError(f"pose frame: magic {magic!r}, expected {POSE_MAGIC!r}", "pose: magic")
        if version != PROTOCOL_VERSION:
            raise ProtocolError(
                f"pose frame: protocol version {version}, this side speaks {PROTOCOL_VERSION}",
                "pose: version",
            )
        if code not in POSE_DTYPE_CODES:
            raise ProtocolError(
                f"pose frame: dtype code {code}, expected 1 (float32) or 2 (float64)", "pose: dtype"
            )
        if (keypoints, per_kp) != (NUM_KEYPOINTS, VALUES_PER_KEYPOINT):
            raise ProtocolError(f"pose frame: {keypoints} x {per_kp} values, expected 25 x 4", "pose: shape")
        if len(payload) != POSE_FRAME_SIZES[code]:
            raise ProtocolError(
                f"pose frame: {len(payload)} bytes, expected {POSE_FRAME_SIZES[code]}", "pose: size"
            )
        if not (math.isfinite(stamp) and math.isfinite(t)):
            raise ProtocolError(f"pose frame: stamp {stamp} / t {t} must be finite", "pose: time")
        values = np.frombuffer(payload, POSE_DTYPE_CODES[code], offset=POSE_HEADER_SIZE)
        return cls(
            seq,
            stamp,
            t,
            values.astype(np.float64).reshape(NUM_KEYPOINTS, VALUES_PER_KEYPOINT),
            bool(flags & 1),
        )

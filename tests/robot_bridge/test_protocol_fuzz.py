"""Any bytes at all: decoding raises ProtocolError or succeeds, never anything else (the bridge counts and goes on)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from robot_bridge import protocol as p


@settings(max_examples=150, deadline=None)
@given(st.binary(max_size=900))
def test_random_bytes_never_escape_as_other_errors(payload):
    for decode in (p.parse_server_message, p.parse_robot_message, p.PoseFrame.from_bytes):
        try:
            decode(payload)
        except p.ProtocolError:
            pass


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats(allow_nan=False) | st.text(max_size=20),
    lambda children: (
        st.lists(children, max_size=4) | st.dictionaries(st.text(max_size=10), children, max_size=4)
    ),
    max_leaves=20,
)


@settings(max_examples=150, deadline=None)
@given(
    st.sampled_from(["primitive", "control", "heartbeat", "ack", "robot_state", "x"]),
    st.dictionaries(
        st.sampled_from(
            [
                "command_id",
                "sender",
                "seq",
                "issued_at",
                "expires_at",
                "primitive",
                "control",
                "otp",
                "protocol_version",
                "extra",
            ]
        ),
        json_values,
        max_size=8,
    ),
)
@pytest.mark.slow
def test_json_with_a_plausible_type_but_random_fields_is_a_protocol_error_or_a_message(kind, fields):
    payload = json.dumps({"type": kind, **fields})
    try:
        message = p.parse_server_message(payload)
    except p.ProtocolError:
        return
    assert message.type == kind


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.float64, (25, 4)),
    st.integers(0, 2**64 - 1),
    st.floats(allow_nan=False, allow_infinity=False),  # a non-finite stamp or t is refused (below)
    st.booleans(),
)
def test_any_float64_pose_round_trips_bit_for_bit(keypoints, seq, stamp, detected):
    frame = p.PoseFrame(seq=seq, stamp=stamp, t=stamp, keypoints=keypoints, detected=detected)
    back = p.PoseFrame.from_bytes(frame.to_bytes())
    assert back.seq == seq and back.detected == detected
    assert back.keypoints.tobytes() == np.ascontiguousarray(keypoints).tobytes()  # NaNs and -0.0 included


@pytest.mark.parametrize("stamp", [math.inf, -math.inf, math.nan])
def test_a_pose_frame_with_a_non_finite_stamp_is_refused(stamp):
    frame = p.PoseFrame(seq=1, stamp=stamp, t=0.0, keypoints=np.zeros((25, 4)))
    with pytest.raises(p.ProtocolError, match="must be finite") as caught:
        p.PoseFrame.from_bytes(frame.to_bytes())
    assert caught.value.reason == "pose: time"

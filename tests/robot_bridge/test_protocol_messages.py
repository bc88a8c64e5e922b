"""Wire messages: JSON round trips, the discriminated unions, clear errors, and the binary pose layout."""

from __future__ import annotations

import json
import struct

import numpy as np
import pytest
from pydantic import ValidationError

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.vocabulary import Control, Primitive
from robot_bridge import protocol as p


def _state(**overrides) -> p.RobotState:
    fields = dict(
        robot_id="fetch1",
        seq=3,
        stamp=1.7e9,
        t=12.3,
        episode=2,
        status=Status.TO_PARTICIPANT,
        arm_status=ArmStatus.STATIONARY,
        base_status=BaseStatus.TO_PARTICIPANT,
        otp=Otp.LEFT,
        base_linear=0.5,
        base_angular=0.0,
        arm_linear=0.0,
        base_x=-1.2,
        base_y=3.0,
        base_theta=-3.07,
        gripper=(0.3, 0.0, 0.9, 0.0, 0.0, 0.0, 1.0),
        handover_goal=(0.85, 0.35, 0.9, 0.0, 0.0, -0.2474, 0.9689),
        primitive=Primitive.APPROACH,
        progress=0.4,
        held=False,
    )
    return p.RobotState(**{**fields, **overrides})


SERVER_MESSAGES = [
    p.new_command(Primitive.REACH, sender="srv", seq=7, command_id="c7", otp=Otp.RIGHT, now=100.0),
    p.new_command(Control.ESTOP, sender="srv", seq=8, command_id="c8", now=100.0),
    p.Heartbeat(sender="srv", seq=1, sent_at=100.0, protocol_version=p.PROTOCOL_VERSION),
]
ROBOT_MESSAGES = [
    _state(),
    p.CommandAck(
        robot_id="fetch1",
        command_id="c7",
        seq=7,
        accepted=False,
        reason=p.RefusalReason.EXPIRED,
        detail="expired 0.2 s ago",
        received_at=100.7,
    ),
    p.ProgressEvent(
        robot_id="fetch1",
        kind=p.EventKind.HELD,
        primitive=Primitive.APPROACH,
        progress=0.5,
        hold_reason=p.HoldReason.SERVER_LOST,
        stamp=1.0,
        t=2.0,
    ),
    p.RobotInfo(
        robot_id="fetch1",
        protocol_version=1,
        backend="sim",
        primitives=tuple(Primitive),
        controls=tuple(Control),
        pose_rate_hz=30,
        pose_dtype="float64",
        heartbeat_timeout_s=0.3,
        counters=p.BridgeCounters(malformed=2),
    ),
]


@pytest.mark.parametrize("message", SERVER_MESSAGES, ids=lambda m: m.type)
def test_server_messages_round_trip_through_the_union(message):
    assert p.parse_server_message(message.to_bytes()) == message


@pytest.mark.parametrize("message", ROBOT_MESSAGES, ids=lambda m: m.type)
def test_robot_messages_round_trip_through_the_union(message):
    decoded = p.parse_robot_message(message.to_bytes())
    assert type(decoded) is type(message) and decoded == message


def test_enums_travel_as_their_fact_text():
    data = json.loads(_state().to_bytes())
    assert data["status"] == "TO PARTICIPANT" and data["otp"] == "LEFT" and data["primitive"] == "APPROACH"


def test_messages_are_frozen_and_reject_unknown_fields():
    ack = ROBOT_MESSAGES[1]
    with pytest.raises(ValidationError):
        ack.accepted = True  # type: ignore[misc]
    payload = json.loads(ack.to_bytes())
    payload["surprise"] = 1
    with pytest.raises(p.ProtocolError, match="surprise"):
        p.parse_robot_message(json.dumps(payload))


@pytest.mark.parametrize(
    "payload, fragment",
    [
        (b'{"type": "teleport"}', "type"),
        (b'{"type": "primitive", "command_id": "x"}', "sender"),
        (b"not json", "server message"),
        (
            b'{"type": "primitive", "command_id": "x", "sender": "s", "seq": 1, "issued_at": 0, '
            b'"expires_at": 1, "primitive": "DANCE"}',
            "primitive",
        ),
        (b"\xff\xfe", "server message"),
    ],
)
def test_bad_payloads_raise_a_protocol_error_naming_the_problem(payload, fragment):
    with pytest.raises(p.ProtocolError) as info:
        p.parse_server_message(payload)
    assert fragment in str(info.value)


def test_a_robot_message_is_not_accepted_as_a_server_message():
    with pytest.raises(p.ProtocolError):
        p.parse_server_message(_state().to_bytes())


def test_oversized_payload_is_refused_before_parsing():
    with pytest.raises(p.ProtocolError, match="exceeds"):
        p.parse_server_message(b" " * (70 * 1024))


def test_otp_only_goes_with_a_primitive():
    with pytest.raises(ValueError, match="OTP"):
        p.new_command(Control.HOLD, sender="s", seq=1, command_id="c", otp=Otp.LEFT)


def test_keys_are_under_one_prefix_and_reject_bad_ids():
    keys = [
        p.pose_key("f1"),
        p.state_key("f1"),
        p.command_key("f1"),
        p.heartbeat_key("f1"),
        p.ack_key("f1"),
        p.event_key("f1"),
        p.info_key("f1"),
        p.robot_alive_key("f1"),
        p.controller_alive_key("f1", "s1"),
    ]
    assert len(set(keys)) == len(keys)
    assert all(k.startswith("handover/v1/robot/f1/") for k in keys)
    assert all(p.robot_id_from_key(k) == "f1" for k in keys)
    for bad in ("", "a/b", "a*", " a"):
        with pytest.raises(ValueError):
            p.pose_key(bad)


# ---------------------------------------------------------------- binary pose frames


def _keypoints(seed=0) -> np.ndarray:
    return np.random.default_rng(seed).uniform(-1, 1, (25, 4))


def test_pose_frame_float64_round_trip_is_exact():
    kp = _keypoints()
    frame = p.PoseFrame(seq=42, stamp=1.7e9 + 0.123, t=12.3, keypoints=kp)
    data = frame.to_bytes()
    assert len(data) == 32 + 800
    back = p.PoseFrame.from_bytes(data)
    assert (back.seq, back.stamp, back.t, back.detected) == (42, frame.stamp, 12.3, True)
    assert np.array_equal(back.keypoints, kp)


def test_pose_frame_float32_is_compact_and_close():
    kp = _keypoints(1)
    data = p.PoseFrame(1, 0.0, 0.0, kp, detected=False).to_bytes("float32")
    assert len(data) == 32 + 400
    back = p.PoseFrame.from_bytes(data)
    assert not back.detected and np.allclose(back.keypoints, kp, atol=1e-6)


def test_pose_layout_matches_the_documented_byte_offsets():
    kp = _keypoints(2)
    data = p.PoseFrame(seq=5, stamp=2.5, t=7.25, keypoints=kp).to_bytes()
    assert data[0:2] == b"HP" and data[2] == 1 and data[3] == 2
    assert struct.unpack_from("<H", data, 4) == (25,) and data[6] == 4 and data[7] == 1
    assert struct.unpack_from("<Q", data, 8) == (5,)
    assert struct.unpack_from("<dd", data, 16) == (2.5, 7.25)
    # keypoint k, field f (x y z confidence) is the float64 at 32 + 8 * (4k + f)
    right_wrist = 16
    assert struct.unpack_from("<d", data, 32 + 8 * (4 * right_wrist + 3))[0] == kp[right_wrist, 3]


@pytest.mark.parametrize(
    "mutate, fragment",
    [
        (lambda b: b[:10], "shorter"),
        (lambda b: b"XX" + b[2:], "magic"),
        (lambda b: b[:2] + bytes([9]) + b[3:], "version"),
        (lambda b: b[:3] + bytes([7]) + b[4:], "dtype"),
        (lambda b: b[:4] + struct.pack("<H", 33) + b[6:], "25 x 4"),
        (lambda b: b + b"\0", "bytes, expected"),
    ],
)
def test_bad_pose_frames_raise_protocol_errors(mutate, fragment):
    good = p.PoseFrame(1, 0.0, 0.0, _keypoints()).to_bytes()
    with pytest.raises(p.ProtocolError, match=fragment):
        p.PoseFrame.from_bytes(mutate(good))


def test_pose_frame_rejects_wrong_shape_on_encode():
    with pytest.raises(ValueError, match="shape"):
        p.PoseFrame(1, 0.0, 0.0, np.zeros((24, 4))).to_bytes()


def _with(message: p.JsonMessage, **changes) -> str:
    """The message's JSON with some fields replaced by raw JSON text (e.g. `"5"` or `Infinity`)."""
    text = json.dumps(json.loads(message.to_bytes()))
    for field, raw in changes.items():
        value = json.dumps(json.loads(message.to_bytes())[field])
        text = text.replace(f'"{field}": {value}', f'"{field}": {raw}', 1)
        assert f'"{field}": {raw}' in text
    return text


@pytest.mark.parametrize(
    "message, changes, reason",
    [
        (SERVER_MESSAGES[0], {"seq": '"5"'}, "primitive.seq: int_type"),
        (SERVER_MESSAGES[0], {"seq": "5.0"}, "primitive.seq: int_type"),
        (SERVER_MESSAGES[0], {"issued_at": '"100.0"'}, "primitive.issued_at: float_type"),
        (SERVER_MESSAGES[0], {"expires_at": "Infinity"}, "primitive.expires_at: finite_number"),
        (SERVER_MESSAGES[1], {"issued_at": "NaN"}, "control.issued_at: finite_number"),
        (SERVER_MESSAGES[2], {"protocol_version": '"1"'}, "heartbeat.protocol_version: int_type"),
        (SERVER_MESSAGES[2], {"sent_at": "-Infinity"}, "heartbeat.sent_at: finite_number"),
    ],
)
def test_server_messages_refuse_loose_types_and_non_finite_numbers(message, changes, reason):
    with pytest.raises(p.ProtocolError) as caught:
        p.parse_server_message(_with(message, **changes))
    assert caught.value.reason == reason


@pytest.mark.parametrize(
    "changes, reason",
    [
        ({"base_x": "Infinity"}, "robot_state.base_x: finite_number"),
        ({"base_y": "NaN"}, "robot_state.base_y: finite_number"),
        ({"seq": '"5"'}, "robot_state.seq: int_type"),
        ({"held": "0"}, "robot_state.held: bool_type"),
        ({"estopped": '"true"'}, "robot_state.estopped: bool_type"),
        ({"episode": "2.5"}, "robot_state.episode: int_type"),
        ({"gripper": "[0.3, 0, 0.9, 0, 0, 0, Infinity]"}, "robot_state.gripper.6: finite_number"),
    ],
)
def test_robot_state_refuses_loose_types_and_non_finite_numbers(changes, reason):
    with pytest.raises(p.ProtocolError) as caught:
        p.parse_robot_message(_with(_state(), **changes))
    assert caught.value.reason == reason


def test_an_integer_is_still_a_valid_float_on_the_wire():
    state = p.parse_robot_message(_with(_state(), base_x="-1", stamp="1700000000"))
    assert state.base_x == -1.0 and isinstance(state.base_x, float)

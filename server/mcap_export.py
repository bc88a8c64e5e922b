"""A session as an MCAP file for Foxglove (`handover-console export-mcap`): robot state, participant pose,
predictions, proposals, decisions and events, each on its own topic (docs/DATA.md, "MCAP export").

The base and gripper poses are ROS 1 `geometry_msgs/PoseStamped` and the participant's skeleton a ROS 1
`visualization_msgs/MarkerArray` in `map` (serialised here, so a lab's ROS tools and Foxglove's 3D panel
read them as they read their own bags); the rest are JSON channels with a JSON schema. Every message is logged at `sessions.started_at + time_s` (nanoseconds).
"""

from __future__ import annotations

import heapq
import json
import math
import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from mcap.writer import CompressionType, Writer

from migrations.m001_study_record import ROBOT_STATE_COLUMNS
from policy.keypoints import KEYPOINT_FIELDS, KEYPOINT_NAMES, NUM_KEYPOINTS, SKELETON_BONES
from robot_bridge.lab import LabLayout
from server.fact_io import check_output_path, output_files
from server.skeleton import confidence_colours, seat, skeleton_frame, skeleton_points
from server.store import Store, StoreError

# ROS 1 message texts (the field lists of std_msgs, geometry_msgs and visualization_msgs 1.13, comments dropped)
_ROS1_MESSAGES = {
    "std_msgs/Header": "uint32 seq\ntime stamp\nstring frame_id\n",
    "geometry_msgs/Pose": "Point position\nQuaternion orientation\n",
    "geometry_msgs/Point": "float64 x\nfloat64 y\nfloat64 z\n",
    "geometry_msgs/Quaternion": "float64 x\nfloat64 y\nfloat64 z\nfloat64 w\n",
    "geometry_msgs/Vector3": "float64 x\nfloat64 y\nfloat64 z\n",
    "std_msgs/ColorRGBA": "float32 r\nfloat32 g\nfloat32 b\nfloat32 a\n",
    "visualization_msgs/Marker": (
        "uint8 ARROW=0\nuint8 CUBE=1\nuint8 SPHERE=2\nuint8 CYLINDER=3\nuint8 LINE_STRIP=4\nuint8 LINE_LIST=5\n"
        "uint8 CUBE_LIST=6\nuint8 SPHERE_LIST=7\nuint8 POINTS=8\nuint8 TEXT_VIEW_FACING=9\nuint8 MESH_RESOURCE=10\n"
        "uint8 TRIANGLE_LIST=11\nuint8 ADD=0\nuint8 MODIFY=0\nuint8 DELETE=2\nuint8 DELETEALL=3\n"
        "std_msgs/Header header\nstring ns\nint32 id\nint32 type\nint32 action\ngeometry_msgs/Pose pose\n"
        "geometry_msgs/Vector3 scale\nstd_msgs/ColorRGBA color\nduration lifetime\nbool frame_locked\n"
        "geometry_msgs/Point[] points\nstd_msgs/ColorRGBA[] colors\nstring text\nstring mesh_resource\n"
        "bool mesh_use_embedded_materials\n"
    ),
}


def ros1_definition(main: str, dependencies: tuple[str, ...]) -> str:
    """A message definition with its dependencies, as `gendeps --cat` prints it (the ros1msg schema)."""
    sections = [f"\n{'=' * 80}\nMSG: {name}\n{_ROS1_MESSAGES[name]}" for name in dependencies]
    return main + "".join(sections)


_GEOMETRY = ("geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion")
POSE_STAMPED = "geometry_msgs/PoseStamped"
POSE_STAMPED_DEFINITION = ros1_definition(
    "std_msgs/Header header\ngeometry_msgs/Pose pose\n", ("std_msgs/Header", *_GEOMETRY)
)
MARKER_ARRAY = "visualization_msgs/MarkerArray"
MARKER_ARRAY_DEFINITION = ros1_definition(
    "visualization_msgs/Marker[] markers\n",
    (
        "visualization_msgs/Marker",
        "std_msgs/Header",
        *_GEOMETRY,
        "geometry_msgs/Vector3",
        "std_msgs/ColorRGBA",
    ),
)
BASE_FRAME, ROBOT_FRAME = "map", "base_link"

_NUMBER = {"type": ["number", "null"]}
_TEXT = {"type": ["string", "null"]}
_TIME = {"time_s": {"type": "number", "description": "session time (s)"}}
_KEYPOINTS = {
    "type": "array",
    "items": {
        "type": "object",
        "properties": {"name": {"type": "string"}, **{f: _NUMBER for f in KEYPOINT_FIELDS}},
    },
}


def _schema(title: str, properties: dict) -> dict:
    return {"title": title, "type": "object", "properties": {**_TIME, **properties}}


# topic -> (JSON schema name, JSON schema); the two PoseStamped topics are listed in TOPICS too
JSON_TOPICS = {
    "/robot/state": _schema(
        "handover_console/RobotState",
        {
            "episode": {"type": "integer"},
            "status": _TEXT,
            "arm_status": _TEXT,
            "base_status": _TEXT,
            "handover_status": _TEXT,
            "handover_type": _TEXT,
            "handover_quality": _TEXT,
            **{c: _NUMBER for c in ROBOT_STATE_COLUMNS},
        },
    ),
    "/participant/pose": _schema("handover_console/BodyPose", {"keypoints": _KEYPOINTS}),
    "/participant/pose_live": _schema(
        "handover_console/LivePose",
        {"seq": {"type": "integer"}, "robot_time": _NUMBER, "keypoints": _KEYPOINTS},
    ),
    "/policy/predictions": _schema(
        "handover_console/Prediction",
        {
            "model_version": _TEXT,
            "decision_point": _TEXT,
            "classifier": _TEXT,
            "probabilities": {"type": "array"},
            "thresholds": {"type": "array"},
            "vote_window_s": _NUMBER,
            "decision": _TEXT,
        },
    ),
    "/policy/proposals": _schema(
        "handover_console/Proposal",
        {
            "id": {"type": "string"},
            "decision_point": _TEXT,
            "primitive": _TEXT,
            "otp": _TEXT,
            "confidence": _NUMBER,
            "probabilities": {"type": "object"},
            "model_version": _TEXT,
            "mode": _TEXT,
            "status": _TEXT,
        },
    ),
    "/operator/decisions": _schema(
        "handover_console/Decision",
        {
            "proposal_id": _TEXT,
            "actor": _TEXT,
            "action": _TEXT,
            "proposed_primitive": _TEXT,
            "proposed_otp": _TEXT,
            "executed_primitive": _TEXT,
            "executed_otp": _TEXT,
            "reaction_time_s": _NUMBER,
            "details": {"type": "object"},
        },
    ),
    "/session/events": _schema(
        "handover_console/Event",
        {"kind": {"type": "string"}, "robot_id": _TEXT, "details": {"type": "object"}},
    ),
}
ROS1_TOPICS = {
    "/robot/base_pose": POSE_STAMPED,
    "/robot/gripper_pose": POSE_STAMPED,
    "/participant/skeleton": MARKER_ARRAY,
}
TOPICS = (*ROS1_TOPICS, *JSON_TOPICS)

_FRAMES = (
    "SELECT time_s, episode, status, arm_status, base_status, handover_status, handover_type, "
    f"handover_quality, {', '.join(ROBOT_STATE_COLUMNS)}, pose FROM frames WHERE session_id = ? ORDER BY step"
)
_ROWS = {  # topic -> (query, columns decoded from JSON text)
    "/policy/predictions": (
        "SELECT time_s, model_version, decision_point, classifier, probabilities, thresholds, vote_window_s, "
        "decision FROM predictions WHERE session_id = ? ORDER BY time_s, id",
        ("probabilities", "thresholds"),
    ),
    "/policy/proposals": (
        "SELECT time_s, id, decision_point, primitive, otp, confidence, probabilities, model_version, mode, "
        "status FROM proposals WHERE session_id = ? ORDER BY time_s, created_at",
        ("probabilities",),
    ),
    "/operator/decisions": (
        "SELECT time_s, proposal_id, actor, action, proposed_primitive, proposed_otp, executed_primitive, "
        "executed_otp, reaction_time_s, details FROM decisions WHERE session_id = ? ORDER BY time_s, id",
        ("details",),
    ),
    "/session/events": (
        "SELECT time_s, kind, robot_id, details FROM events WHERE session_id = ? AND time_s IS NOT NULL "
        "ORDER BY time_s, id",
        ("details",),
    ),
}
_HEADER = struct.Struct("<III")
_POSE = struct.Struct("<7d")


def pose_stamped(seq: int, stamp_ns: int, frame_id: str, xyz: tuple, quaternion: tuple) -> bytes:
    """ROS 1 serialisation of a geometry_msgs/PoseStamped."""
    frame = frame_id.encode()
    sec, nsec = divmod(stamp_ns, 1_000_000_000)
    return (
        _HEADER.pack(seq, sec, nsec) + struct.pack("<I", len(frame)) + frame + _POSE.pack(*xyz, *quaternion)
    )


def _ros1_string(text: str) -> bytes:
    data = text.encode()
    return struct.pack("<I", len(data)) + data


_BONE_A, _BONE_B = np.array(SKELETON_BONES).T
_BONE_ENDS = np.array(SKELETON_BONES).ravel()  # a LINE_LIST: both ends of every bone, bone after bone
_SKELETON_SEAT = seat(LabLayout())  # the nominal lab, as the 3D view draws it
_SKELETON_FRAME = skeleton_frame(*_SKELETON_SEAT)
_TWO, _FRAME_ID = struct.pack("<I", 2), _ros1_string(BASE_FRAME)
SKELETON_LIFETIME_S = 0.3  # a skeleton fades when the frames stop having a pose (3 steps)
_NO_TEXT = _ros1_string("") * 2 + b"\x00"  # text, mesh_resource, mesh_use_embedded_materials


def _marker_parts(marker_id: int, kind: int, size: float, count: int) -> tuple[bytes, bytes]:
    """The constant bytes of a skeleton marker around its points: (ns ... points count, colours count)."""
    identity, white = (0.0,) * 6 + (1.0,), (1.0,) * 4  # the pose; a colour the colours list overrides
    lifetime = divmod(round(SKELETON_LIFETIME_S * 1e9), 1_000_000_000)
    # id, type, action ADD, pose, scale, colour, lifetime, frame_locked
    fixed = struct.pack("<iii7d3d4fiiB", marker_id, kind, 0, *identity, *(size,) * 3, *white, *lifetime, 0)
    return _ros1_string("skeleton") + fixed + struct.pack("<I", count), struct.pack("<I", count)


_BONES_PARTS = _marker_parts(0, 5, 0.02, len(_BONE_ENDS))  # LINE_LIST
_JOINTS_PARTS = _marker_parts(1, 7, 0.05, NUM_KEYPOINTS)  # SPHERE_LIST


def skeleton_marker_arrays(poses: np.ndarray, first_seq: int, stamps: list[int]) -> list[bytes | None]:
    """visualization_msgs/MarkerArray (ROS 1 bytes) of the participant in `map` for each pose of (N, 100)
    `poses`: the bones as a LINE_LIST (id 0, 2 cm lines) and the keypoints as a SPHERE_LIST (id 1, 5 cm),
    coloured by confidence as in the 3D view; None for a pose with no keypoint seen. Computed for the whole
    batch at once (numpy's per-call cost would otherwise dominate)."""
    kp = poses.reshape(len(stamps), NUM_KEYPOINTS, 4)
    confidence = kp[..., 3]
    world = skeleton_points(kp, _SKELETON_FRAME)
    rgba = np.ones((*confidence.shape, 4))
    rgba[..., :3] = confidence_colours(confidence) / 255.0
    # a bone takes the colour of its less confident end (the 3D view's min of the two confidences)
    weaker = np.where(confidence[:, _BONE_A] <= confidence[:, _BONE_B], _BONE_A, _BONE_B)
    bone_rgba = np.take_along_axis(rgba, np.repeat(weaker, 2, axis=1)[..., None], axis=1)
    bone_points = world[:, _BONE_ENDS]
    out: list[bytes | None] = []
    rgba, bone_rgba = rgba.astype("<f4"), bone_rgba.astype("<f4")
    for i, (stamp, seen) in enumerate(zip(stamps, (confidence > 0).any(axis=1))):
        if not seen:
            out.append(None)
            continue
        sec, nsec = divmod(stamp, 1_000_000_000)
        header = _HEADER.pack(first_seq + i, sec, nsec) + _FRAME_ID
        out.append(
            b"".join(
                (
                    _TWO,
                    header,
                    _BONES_PARTS[0],
                    bone_points[i].tobytes(),
                    _BONES_PARTS[1],
                    bone_rgba[i].tobytes(),
                    _NO_TEXT,
                    header,
                    _JOINTS_PARTS[0],
                    world[i].tobytes(),
                    _JOINTS_PARTS[1],
                    rgba[i].tobytes(),
                    _NO_TEXT,
                )
            )
        )
    return out


def _finite(value):
    return None if isinstance(value, float) and not math.isfinite(value) else value


def _json(record: dict) -> bytes:
    return json.dumps(record, separators=(",", ":"), allow_nan=False).encode()


def _number(value: float) -> str:
    return repr(value) if math.isfinite(value) else "null"


# the pose messages with %s for their header fields and 100 numbers (faster than json.dumps)
_KEYPOINTS_JSON = (
    '"keypoints":['
    + ",".join(
        '{"name":"' + name + '",' + ",".join(f'"{field}":%s' for field in KEYPOINT_FIELDS) + "}"
        for name in KEYPOINT_NAMES
    )
    + "]}"
)
_POSE_JSON = '{"time_s":%s,' + _KEYPOINTS_JSON
_LIVE_POSE_JSON = '{"time_s":%s,"seq":%s,"robot_time":%s,' + _KEYPOINTS_JSON
_LIVE_POSE = "SELECT received_at, seq, robot_time, pose FROM pose_frames WHERE session_id = ? ORDER BY received_at, seq"


def _pose_numbers(blob: bytes):
    pose = np.frombuffer(blob, "<f8").tolist()
    return map(float.__repr__, pose) if all(map(math.isfinite, pose)) else map(_number, pose)


_BATCH = 1024  # frames read and turned into skeleton markers at once
_STATE_NAMES = (
    "episode",
    "status",
    "arm_status",
    "base_status",
    "handover_status",
    "handover_type",
    "handover_quality",
    *ROBOT_STATE_COLUMNS,
)
_BASE = [_STATE_NAMES.index(c) for c in ("base_x", "base_y", "base_theta")]
_GRIPPER = [_STATE_NAMES.index(f"gripper_{c}") for c in ("x", "y", "z", "qx", "qy", "qz", "qw")]


def _all_finite(values) -> bool:
    return None not in values and all(map(math.isfinite, values))


def _frame_messages(store: Store, session_id: int, start_ns: int) -> Iterator[tuple[str, int, bytes]]:
    """(topic, log time, message bytes) for the five per-frame topics, frame by frame (read in batches)."""
    cursor, n = store.db.execute(_FRAMES, [session_id]), 0
    while rows := cursor.fetchmany(_BATCH):
        stamps = [start_ns + round(row[0] * 1e9) for row in rows]
        skeletons = skeleton_marker_arrays(np.frombuffer(b"".join(row[-1] for row in rows), "<f8"), n, stamps)
        for row, stamp, skeleton in zip(rows, stamps, skeletons):
            yield from _one_frame(n, row, stamp, skeleton)
            n += 1


def _one_frame(n: int, row: tuple, stamp: int, skeleton: bytes | None) -> Iterator[tuple[str, int, bytes]]:
    time_s, fields, blob = row[0], row[1:-1], row[-1]
    state = {"time_s": time_s, **{k: _finite(v) for k, v in zip(_STATE_NAMES, fields)}}
    yield "/robot/state", stamp, _json(state)
    base = [fields[k] for k in _BASE]
    if _all_finite(base):
        x, y, theta = base
        quaternion = (0.0, 0.0, math.sin(theta / 2), math.cos(theta / 2))
        yield "/robot/base_pose", stamp, pose_stamped(n, stamp, BASE_FRAME, (x, y, 0.0), quaternion)
    gripper = [fields[k] for k in _GRIPPER]
    if _all_finite(gripper):
        yield "/robot/gripper_pose", stamp, pose_stamped(n, stamp, ROBOT_FRAME, gripper[:3], gripper[3:])
    yield "/participant/pose", stamp, (_POSE_JSON % (repr(time_s), *_pose_numbers(blob))).encode()
    if skeleton is not None:
        yield "/participant/skeleton", stamp, skeleton


def _live_pose_messages(store: Store, session_id: int, started_at: float) -> Iterator[tuple[str, int, bytes]]:
    """Every pose frame a live session received (10-30 Hz), logged when the server received it."""
    for received_at, seq, robot_time, blob in store.db.execute(_LIVE_POSE, [session_id]):
        header = (repr(received_at - started_at), seq, repr(robot_time))
        yield (
            "/participant/pose_live",
            round(received_at * 1e9),
            (_LIVE_POSE_JSON % (*header, *_pose_numbers(blob))).encode(),
        )


def _row_messages(
    store: Store, session_id: int, topic: str, start_ns: int
) -> Iterator[tuple[str, int, bytes]]:
    query, json_columns = _ROWS[topic]
    cursor = store.db.execute(query, [session_id])
    columns = [d[0] for d in cursor.description]
    for values in cursor:
        record = {c: _finite(v) for c, v in zip(columns, values)}
        for c in json_columns:
            record[c] = json.loads(record[c]) if record[c] is not None else None
        yield topic, start_ns + round(record["time_s"] * 1e9), _json(record)


def write_mcap(store: Store, session_id: int, out: str | Path) -> dict[str, int]:
    """Write session `session_id` to `out` (checked first; the file appears only when complete).
    Returns the number of messages per topic. StoreError for an unknown session or one without frames."""
    out = check_output_path(out)
    meta = store.session(session_id)
    if store.db.execute("SELECT 1 FROM frames WHERE session_id = ? LIMIT 1", [session_id]).fetchone() is None:
        raise StoreError(f"session {session_id} has no frames to export")
    start_ns = round(meta["started_at"] * 1e9)
    counts = dict.fromkeys(TOPICS, 0)
    with output_files(out) as (temp,), temp.open("wb") as f:
        writer = Writer(f, compression=CompressionType.ZSTD)
        writer.start(profile="", library="handover-console")
        ros1_schemas = {
            name: writer.register_schema(name, "ros1msg", definition.encode())
            for name, definition in (
                (POSE_STAMPED, POSE_STAMPED_DEFINITION),
                (MARKER_ARRAY, MARKER_ARRAY_DEFINITION),
            )
        }
        channels = {
            topic: writer.register_channel(topic, "ros1", ros1_schemas[name])
            for topic, name in ROS1_TOPICS.items()
        }
        for topic, schema in JSON_TOPICS.items():
            schema_id = writer.register_schema(schema["title"], "jsonschema", json.dumps(schema).encode())
            channels[topic] = writer.register_channel(topic, "json", schema_id)
        writer.add_metadata(
            "session",
            {k: str(meta[k]) for k in ("id", "condition", "robot_id", "source", "source_name", "started_at")},
        )
        sources = [
            _frame_messages(store, session_id, start_ns),
            _live_pose_messages(store, session_id, meta["started_at"]),
        ]
        sources += [_row_messages(store, session_id, topic, start_ns) for topic in _ROWS]
        # each source is in time order; merged, the file is too (chunks that do not overlap in time)
        for topic, stamp, data in heapq.merge(*sources, key=lambda message: message[1]):
            writer.add_message(channels[topic], stamp, data, stamp, sequence=counts[topic])
            counts[topic] += 1
        writer.finish()
    return counts

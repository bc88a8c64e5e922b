"""`export-mcap`: a session synthesised by the simulator (`synth`: 30 s) and imported (plus logged predictions,
proposals, decisions and an event in the same SQLite file) written as MCAP and read back with mcap's own reader and mcap-ros1-support's ROS 1 decoder."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap_ros1.decoder import DecoderFactory

from policy.keypoints import SKELETON_BONES
from robot_bridge.lab import LabLayout
from robot_bridge.sim.synth import synthesize
from server.cli import main
from server.fact_io import import_fact_file
from server.mcap_export import TOPICS
from server.skeleton import confidence_colours, seat, skeleton_in_map
from server.store import open_store
from tests.server.test_fact_cli_errors import fails

ROWS = 300  # 30 s of 0.1 s steps


@pytest.fixture(autouse=True)
def no_database_variable(monkeypatch):
    monkeypatch.delenv("HANDOVER_DATABASE", raising=False)


@pytest.fixture
def study(tmp_path):
    (fact,) = synthesize(
        participants=1, minutes=ROWS / 600, out_dir=tmp_path / "synth", workers=1, progress=False
    )
    db = tmp_path / "study.db"
    store = open_store(db)
    try:
        session_id = import_fact_file(store, fact)
        with store.conn:
            store.db.execute(
                "INSERT INTO predictions (session_id, time_s, created_at, model_version, decision_point, "
                "classifier, probabilities, thresholds, vote_window_s, decision) "
                "VALUES (?, 1.5, 0, 'hc-1', 'START_EPISODE', 'episode_start', '[0.8, 0.2]', '[0.5]', 0.5, 'go')",
                [session_id],
            )
            store.db.execute(
                "INSERT INTO proposals (id, session_id, created_at, time_s, decision_point, primitive, otp, "
                "confidence, probabilities, model_version, mode, status) VALUES ('prop-1', ?, 0, 1.6, "
                "'START_EPISODE', 'APPROACH', 'LEFT', 0.8, '{\"otp\": [0.7, 0.2, 0.1]}', 'hc-1', 'assist', "
                "'approved')",
                [session_id],
            )
            for k, action in enumerate(("change_otp", "hold")):
                store.db.execute(
                    "INSERT INTO decisions (session_id, proposal_id, created_at, time_s, actor, action, "
                    "executed_primitive, executed_otp, reaction_time_s, details) VALUES (?, ?, 0, ?, 'tab1', ?, "
                    "'APPROACH', 'RIGHT', 0.9, '{\"person\": \"ana\"}')",
                    [session_id, "prop-1" if k == 0 else None, 2.5 + k, action],
                )
            store.db.execute(
                "INSERT INTO events (session_id, robot_id, created_at, time_s, kind, details) "
                "VALUES (?, 'fetch1', 0, 3.0, 'estop', '{}')",
                [session_id],
            )
            gap = np.frombuffer(
                store.db.execute("SELECT pose FROM frames WHERE step = 5").fetchone()[0], "<f8"
            ).copy()
            gap[0] = np.nan  # a keypoint the estimator lost, and a step without base odometry
            store.db.execute("UPDATE frames SET base_x = NULL, pose = ? WHERE step = 5", [gap.tobytes()])
            started = store.session(session_id)["started_at"]
            for seq in range(3):  # pose frames as a live session receives them (here 25 Hz)
                live = np.arange(100, dtype="<f8") + seq
                store.db.execute(
                    "INSERT INTO pose_frames (session_id, seq, robot_time, received_at, pose) VALUES (?, ?, ?, ?, ?)",
                    [session_id, seq, 100.0 + seq / 25, started + 2.0 + seq / 25, live.tobytes()],
                )
        frames = store.db.execute(
            "SELECT time_s, base_x, base_y, base_theta, gripper_z, pose FROM frames WHERE session_id = ? "
            "ORDER BY step",
            [session_id],
        ).fetchall()
        started_at = store.session(session_id)["started_at"]
    finally:
        store.close()
    return db, session_id, frames, started_at


class JsonDecoders(McapDecoderFactory):
    def decoder_for(self, message_encoding, schema):
        return json.loads if message_encoding == "json" and schema.encoding == "jsonschema" else None


def read_back(path):
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), JsonDecoders()])
        summary = reader.get_summary()
        channels = {c.id: c.topic for c in summary.channels.values()}
        counts = {channels[k]: v for k, v in summary.statistics.channel_message_counts.items()}
        messages: dict[str, list] = {}
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=True):
            assert channel.message_encoding == ("ros1" if schema.encoding == "ros1msg" else "json")
            messages.setdefault(channel.topic, []).append((message, decoded))
    return counts, messages


def test_a_session_reads_back_topic_by_topic_with_its_values(study, tmp_path, capsys):
    db, session_id, frames, started_at = study
    out = tmp_path / "session.mcap"
    assert main(["export-mcap", str(session_id), "--out", str(out), "--db", str(db)]) == 0
    assert f"wrote {out}" in capsys.readouterr().out
    counts, messages = read_back(out)
    with open(out, "rb") as f:  # written in time order: Foxglove seeks without re-sorting overlapping chunks
        stamps = [message.log_time for _, _, message in make_reader(f).iter_messages(log_time_order=False)]
    assert stamps == sorted(stamps)
    assert set(counts) == set(TOPICS)
    assert counts == {
        "/robot/base_pose": ROWS - 1,
        "/robot/gripper_pose": ROWS,
        "/robot/state": ROWS,
        "/participant/pose": ROWS,
        "/participant/pose_live": 3,
        "/participant/skeleton": ROWS,
        "/policy/predictions": 1,
        "/policy/proposals": 1,
        "/operator/decisions": 2,
        "/session/events": 1,
    }
    assert messages["/session/events"][0][1]["kind"] == "estop"

    k = 37  # one step, checked on every frame topic against the study record
    time_s, x, y, theta, gripper_z, pose_blob = frames[k]
    message, base = messages["/robot/base_pose"][k - 1]  # step 5 has none
    assert message.log_time == round(started_at * 1e9) + round(time_s * 1e9)
    assert base._type == "geometry_msgs/PoseStamped" and base.header.frame_id == "map"
    assert (base.pose.position.x, base.pose.position.y) == (x, y)
    assert math.isclose(
        2 * math.atan2(base.pose.orientation.z, base.pose.orientation.w), theta, abs_tol=1e-12
    )
    assert messages["/robot/gripper_pose"][k][1].pose.position.z == gripper_z
    keypoints = messages["/participant/pose"][k][1]["keypoints"]
    pose = np.frombuffer(pose_blob, "<f8").reshape(25, 4)
    assert (
        keypoints[0]["name"] == "nose"
        and [keypoints[11][f] for f in ("x", "y", "z")] == pose[11, :3].tolist()
    )
    assert messages["/robot/state"][k][1]["base_x"] == x
    assert messages["/robot/state"][5][1]["base_x"] is None
    assert messages["/participant/pose"][5][1]["keypoints"][0]["x"] is None  # NaN: null, still valid JSON

    message, skeleton = messages["/participant/skeleton"][k]  # Foxglove's 3D panel draws MarkerArrays
    assert skeleton._type == "visualization_msgs/MarkerArray"
    assert message.log_time == round(started_at * 1e9) + round(time_s * 1e9)
    bones, joints = skeleton.markers
    assert (bones.type, joints.type, bones.header.frame_id, bones.ns) == (5, 7, "map", "skeleton")
    assert (bones.id, joints.id) == (0, 1)
    world, confidence = skeleton_in_map(pose, *seat(LabLayout()))  # where the 3D view puts it
    assert np.allclose([(q.x, q.y, q.z) for q in joints.points], world, rtol=0, atol=1e-12)
    assert len(bones.points) == 2 * len(SKELETON_BONES) and len(bones.colors) == len(bones.points)
    a, b = SKELETON_BONES[10]
    assert np.allclose([(q.x, q.y, q.z) for q in bones.points[20:22]], world[[a, b]], rtol=0, atol=1e-12)
    assert [round(c.g * 255) for c in joints.colors[:3]] == confidence_colours(confidence[:3])[:, 1].tolist()
    assert bones.lifetime.to_sec() == pytest.approx(0.3) and joints.scale.x == 0.05
    lost = messages["/participant/skeleton"][5][1].markers[1].points[0]  # NaN x: at the chest's x, finite
    gap_world, _ = skeleton_in_map(np.frombuffer(frames[5][5], "<f8"), *seat(LabLayout()))
    assert (lost.x, lost.y, lost.z) == tuple(gap_world[0]) and all(
        map(math.isfinite, (lost.x, lost.y, lost.z))
    )

    live = messages["/participant/pose_live"][2]
    assert live[0].log_time == round((started_at + 2.0 + 2 / 25) * 1e9)
    assert (live[1]["seq"], live[1]["robot_time"], live[1]["keypoints"][1]["y"]) == (2, 100.0 + 2 / 25, 7.0)
    assert math.isclose(live[1]["time_s"], 2.0 + 2 / 25, abs_tol=1e-6)
    proposal = messages["/policy/proposals"][0][1]
    assert (proposal["id"], proposal["primitive"], proposal["otp"]) == ("prop-1", "APPROACH", "LEFT")
    assert proposal["probabilities"] == {"otp": [0.7, 0.2, 0.1]}
    decisions = [d for _, d in messages["/operator/decisions"]]
    assert [(d["action"], d["proposal_id"]) for d in decisions] == [("change_otp", "prop-1"), ("hold", None)]
    assert decisions[0]["details"] == {"person": "ana"}
    assert messages["/policy/predictions"][0][1]["probabilities"] == [0.8, 0.2]


def test_bad_paths_and_sessions_get_one_line_and_no_file(study, tmp_path):
    db, session_id, _, _ = study
    cases = {  # (session, out, database) -> what the line must say
        (session_id, tmp_path / "no" / "x.mcap", db): "does not exist",
        (session_id, tmp_path, db): "is a directory",
        (99, tmp_path / "x.mcap", db): "no session with id 99",
        (1, tmp_path / "x.mcap", tmp_path / "x.db"): "x.db",
    }
    for (session, out, database), says in cases.items():
        message = fails("export-mcap", str(session), "--out", str(out), "--db", str(database))
        assert message.startswith("handover-console export-mcap: error: ") and says in message, message
    assert not list(tmp_path.glob("*.mcap")) and not list(tmp_path.glob(".*.part"))

"""A small study record built by hand in a real SQLite file, with the values tests compute from by hand."""

from __future__ import annotations

import json
from pathlib import Path

from server.store import Store, open_store

# (number, start, end, type, otp, length, pause work, pause storage)
EPISODES = {
    1: [
        (0, 0, 100, "ROBOT TO HUMAN", "LEFT", 100, 20, 30),
        (1, 100, 180, "HUMAN TO ROBOT", "MIDDLE", 80, 10, 20),
        (2, 180, 300, "ROBOT TO HUMAN", "LEFT", 120, 30, 40),
        (3, 300, 390, "BOTH", "RIGHT", 90, None, 25),
        (4, 390, 500, "ROBOT TO HUMAN", "LEFT", 110, 15, 35),
    ],
    2: [
        (0, 0, 150, "HUMAN TO ROBOT", "MIDDLE", 150, 40, 50),
        (1, 150, 280, "ROBOT TO HUMAN", "RIGHT", 130, 30, 45),
    ],
}
# (session, episode, revision, quality, errors)
ANNOTATIONS = [
    (1, 0, 1, "GOOD", []),
    (1, 1, 1, "BAD", ["timing_early"]),
    (1, 2, 1, "GOOD", []),
    (1, 2, 2, "BAD", ["wrong_location", "timing_late"]),
    (1, 3, 1, "NEUTRAL", []),
    (2, 0, 1, "BAD", ["no_reaction"]),
    (2, 1, 1, "GOOD", []),
]
# (id, time, primitive, otp, status)
PROPOSALS = [
    ("p1", 10, "REACH", "LEFT", "approved"),
    ("p2", 110, "REACH", "MIDDLE", "rejected"),
    ("p3", 190, "REACH", "LEFT", "approved"),
    ("p4", 298, "APPROACH", "RIGHT", "expired"),
    ("p5", 400, "REACH", "RIGHT", "approved"),
]
# (session, time, actor, action, proposal, proposed primitive, proposed otp, executed primitive, executed otp, reaction)
DECISIONS = [
    (1, 12, "op", "approve", "p1", "REACH", "LEFT", "REACH", "LEFT", 2.0),
    (1, 113, "op", "reject", "p2", "REACH", "MIDDLE", None, None, 3.0),
    (1, 120, "op", "manual", None, None, None, "REACH", "MIDDLE", None),
    (1, 191, "op", "approve", "p3", "REACH", "LEFT", "REACH", "LEFT", 1.0),
    (1, 299.5, "op", "manual", None, None, None, "APPROACH", "RIGHT", None),
    (1, 404, "op", "change_otp", "p5", "REACH", "RIGHT", "REACH", "LEFT", 4.0),
    (2, 20, "op", "manual", None, None, None, "REACH", "MIDDLE", None),
]


def build(path: Path) -> Store:
    store = open_store(path)
    db = store.conn
    db.execute("INSERT INTO participants (id, code, created_at) VALUES (1, 'P01', 0), (2, 'P02', 0)")
    db.execute(
        "INSERT INTO sessions (id, participant_id, condition, model_version, started_at, ended_at)"
        " VALUES (1, 1, 'assist', 'm1', 1000, 1600), (2, 2, 'teleop', NULL, 5000, 5300)"
    )
    for session, rows in EPISODES.items():
        for number, start, end, kind, otp, length, work, storage in rows:
            db.execute(
                "INSERT INTO episodes (session_id, number, start_time_s, end_time_s, handover_type, otp,"
                " length_s, pause_work_s, pause_storage_s) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                [session, number, start, end, kind, otp, length, work, storage],
            )
    for session, episode, revision, quality, errors in ANNOTATIONS:
        db.execute(
            "INSERT INTO annotations (session_id, episode, revision, quality, errors, author, created_at)"
            " VALUES (?, ?, ?, ?, ?, 'obs', 0)",
            [session, episode, revision, quality, json.dumps(errors)],
        )
    for pid, time_s, primitive, otp, status in PROPOSALS:
        db.execute(
            "INSERT INTO proposals (id, session_id, created_at, time_s, decision_point, primitive, otp, mode,"
            " status, model_version) VALUES (?, 1, ?, ?, 'x', ?, ?, 'assist', ?, 'm1')",
            [pid, 1000 + time_s, time_s, primitive, otp, status],
        )
    for row in DECISIONS:
        db.execute(
            "INSERT INTO decisions (session_id, created_at, time_s, actor, action, proposal_id, proposed_primitive,"
            " proposed_otp, executed_primitive, executed_otp, reaction_time_s) VALUES (?, 0, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
            list(row),
        )
    for i, version in enumerate(["m1", "m1", "m1", "m2", "m2"]):
        db.execute(
            "INSERT INTO predictions (session_id, time_s, created_at, model_version, decision_point, classifier,"
            " probabilities, thresholds, vote_window_s) VALUES (1, ?, 0, ?, 'x', 'otp', '[]', '[]', 0.5)",
            [i, version],
        )
    return store

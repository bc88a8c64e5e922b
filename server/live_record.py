"""SQL of the live study record: what a LiveSession writes, as small functions over a Store.

Durable writers (run inside `Recorder.durable`) take the store; telemetry
statements are constants queued with `Recorder.telemetry`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from robot_bridge.protocol import Command, PrimitiveCommand
from server.store import Store, as_json

INSERT_PROPOSAL = (
    "INSERT INTO proposals (id, session_id, prediction_id, created_at, time_s, decision_point, primitive, otp,"
    " confidence, probabilities, model_version, mode, expires_at, status) VALUES (?, ?, NULL, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, 'pending')"
)
UPDATE_PROPOSAL = "UPDATE proposals SET status = ?, resolved_at = ? WHERE id = ?"
INSERT_PREDICTION = (
    "INSERT INTO predictions (session_id, time_s, created_at, model_version, decision_point, classifier,"
    " probabilities, thresholds, vote_window_s, decision) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
)
INSERT_POSE = "INSERT OR IGNORE INTO pose_frames (session_id, seq, robot_time, received_at, pose) VALUES (?, ?, ?, ?, ?)"
INSERT_ACK = "INSERT INTO acks (command_id, robot_id, received_at, accepted, reason, robot_time) VALUES (?, ?, ?, ?, ?, ?)"
INSERT_EVENT = (
    "INSERT INTO events (session_id, robot_id, created_at, time_s, kind, details) VALUES (?, ?, ?, ?, ?, ?)"
)
INSERT_EPISODE = "INSERT OR IGNORE INTO episodes (session_id, number, start_time_s) VALUES (?, ?, ?)"
FINISH_EPISODE = (
    "UPDATE episodes SET end_time_s = ?, handover_type = ?, otp = ?, length_s = ?, pause_work_s = ?, pause_storage_s = ?"
    " WHERE session_id = ? AND number = ?"
)


@dataclass
class DecisionRow:
    session_id: int | None
    time_s: float
    actor: str
    action: str
    proposal_id: str | None = None
    proposed_primitive: str | None = None
    proposed_otp: str | None = None
    executed_primitive: str | None = None
    executed_otp: str | None = None
    reaction_time_s: float | None = None
    details: dict | None = None


def insert_decision(store: Store, d: DecisionRow, created_at: float) -> int | None:
    if d.session_id is None:
        return None
    cur = store.conn.execute(
        "INSERT INTO decisions (session_id, proposal_id, created_at, time_s, actor, action, proposed_primitive,"
        " proposed_otp, executed_primitive, executed_otp, reaction_time_s, details) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        [d.session_id, d.proposal_id, created_at, d.time_s, d.actor, d.action, d.proposed_primitive, d.proposed_otp,
         d.executed_primitive, d.executed_otp, d.reaction_time_s, as_json(d.details or {})],
    )  # fmt: skip
    return cur.lastrowid


def insert_command(
    store: Store, command: Command, robot_id: str, session_id: int | None, decision_id: int | None
) -> None:
    if isinstance(command, PrimitiveCommand):
        kind, name, otp = "primitive", command.primitive.value, command.otp.value if command.otp else None
    else:
        kind, name, otp = "control", command.control.value, None
    store.conn.execute(
        "INSERT INTO commands (id, session_id, robot_id, decision_id, seq, kind, name, otp, issued_at, expires_at, payload)"
        " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        [command.command_id, session_id, robot_id, decision_id, command.seq, kind, name, otp, command.issued_at,
         command.expires_at, command.model_dump_json()],
    )  # fmt: skip


def insert_event(
    store: Store, session_id: int | None, robot_id: str, time_s: float | None, kind: str, details: dict
) -> None:
    store.conn.execute(INSERT_EVENT, [session_id, robot_id, time.time(), time_s, kind, as_json(details)])


def start_live_session(
    store: Store,
    robot_id: str,
    condition: str,
    participant_id: int | None,
    model_version: str | None,
    notes: str = "",
) -> tuple[int, float]:
    started = time.time()
    cur = store.conn.execute(
        "INSERT INTO sessions (participant_id, condition, robot_id, model_version, source, started_at, notes)"
        " VALUES (?, ?, ?, ?, 'live', ?, ?)",
        [participant_id, condition, robot_id, model_version, started, notes],
    )
    return cur.lastrowid, started


def end_live_session(store: Store, session_id: int, time_s: float) -> None:
    store.conn.execute(
        "UPDATE sessions SET ended_at = ? WHERE id = ? AND ended_at IS NULL", [time.time(), session_id]
    )
    store.conn.execute(
        "UPDATE stages SET end_time_s = ? WHERE session_id = ? AND end_time_s IS NULL", [time_s, session_id]
    )

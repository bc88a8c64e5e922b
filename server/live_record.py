"""SQL of the live study record: what a LiveSession writes, as small functions over a Store.

Durable records go through the journal (`Recorder.journal`, server/journal.py) as
`(kind, payload)` items that `apply_item` writes; other durable writers (run inside
`Recorder.durable`) take the store; telemetry statements are constants queued with
`Recorder.telemetry`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

from robot_bridge.protocol import Command, PrimitiveCommand
from server.store import Store, as_json

if TYPE_CHECKING:
    from server.api_models import ProposalView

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


INSERT_DECISION = (
    "INSERT INTO decisions (id, session_id, proposal_id, created_at, time_s, actor, action, proposed_primitive,"
    " proposed_otp, executed_primitive, executed_otp, reaction_time_s, details) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
)


def decision_row(d: DecisionRow, created_at: float, decision_id: int | None = None) -> list:
    return [
        decision_id,
        d.session_id,
        d.proposal_id,
        created_at,
        d.time_s,
        d.actor,
        d.action,
        d.proposed_primitive,
        d.proposed_otp,
        d.executed_primitive,
        d.executed_otp,
        d.reaction_time_s,
        as_json(d.details or {}),
    ]


def insert_decision(store: Store, d: DecisionRow, created_at: float) -> int | None:
    if d.session_id is None:
        return None
    return store.conn.execute(INSERT_DECISION, decision_row(d, created_at)).lastrowid


def command_row(command: Command, robot_id: str, session_id: int | None, decision_id: int | None) -> list:
    """The `commands` row of a command (a journal item's payload)."""
    if isinstance(command, PrimitiveCommand):
        kind, name, otp = "primitive", command.primitive.value, command.otp.value if command.otp else None
    else:
        kind, name, otp = "control", command.control.value, None
    return [
        command.command_id,
        session_id,
        robot_id,
        decision_id,
        command.seq,
        kind,
        name,
        otp,
        command.issued_at,
        command.expires_at,
        command.model_dump_json(),
    ]


INSERT_COMMAND = (
    "INSERT INTO commands (id, session_id, robot_id, decision_id, seq, kind, name, otp, issued_at, expires_at, payload)"
    " VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)"
)


def insert_command(
    store: Store, command: Command, robot_id: str, session_id: int | None, decision_id: int | None
) -> None:
    store.conn.execute(INSERT_COMMAND, command_row(command, robot_id, session_id, decision_id))


# ------------------------------------------------------------ journal items (server/journal.py): [sql, params]


def decision_items(d: DecisionRow, created_at: float, decision_id: int | None) -> list[list]:
    """The decision's row as journal items (none without a session: `decisions.session_id` is required)."""
    return [] if d.session_id is None else [[INSERT_DECISION, decision_row(d, created_at, decision_id)]]


def event_item(session_id: int | None, robot_id: str, time_s: float | None, kind: str, details: dict) -> list:
    return [INSERT_EVENT, [session_id, robot_id, time.time(), time_s, kind, as_json(details)]]


JOURNAL_SQL = frozenset({INSERT_PROPOSAL, UPDATE_PROPOSAL, INSERT_DECISION, INSERT_COMMAND, INSERT_EVENT})


def proposal_item(p: ProposalView, session_id: int, time_s: float) -> list:
    """The journal item that records a new pending proposal."""
    row = [p.id, session_id, p.created_at, time_s, p.decision_point.value, p.primitive.value]
    row += [p.otp.value if p.otp else None, p.confidence, as_json(p.probabilities), p.model_version]
    return [INSERT_PROPOSAL, [*row, p.mode.value, p.expires_at or p.execute_at]]


def apply_item(store: Store, item: list) -> None:
    """Write one journal item to the study record (only the statements above: the journal is data, not code)."""
    sql, params = item
    if sql not in JOURNAL_SQL:
        raise ValueError(f"not a journal statement: {str(sql)[:60]!r}")
    store.conn.execute(sql, params)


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

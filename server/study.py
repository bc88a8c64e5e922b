"""Participants, sessions, stages, episodes and annotations: reads as API views, writes via the recorder.

Reads take a `Store` (the runtime's read connection); writes are durable
functions for `Recorder.durable` so they are ordered with the live record.
"""

from __future__ import annotations

import json
import time

from server.api_models import (
    AnnotationIn,
    AnnotationView,
    DecisionView,
    EpisodeView,
    ParticipantView,
    ProposalView,
    SessionView,
    StageName,
    StageView,
)
from server.control import ActionError
from server.fact_io import ensure_participant
from server.store import Store, as_json

PAUSE_STAGES = {StageName.QUESTIONNAIRE.value}


def _one(store: Store, sql: str, params: list, what: str) -> dict:
    rows = list(store.db.query(sql, params))
    if not rows:
        raise ActionError(404, f"no {what}")
    return rows[0]


# ------------------------------------------------------------ participants


def participants(store: Store) -> list[ParticipantView]:
    return [
        ParticipantView(**r)
        for r in list(store.db.query("SELECT id, code, notes, created_at FROM participants ORDER BY id", []))
    ]


def create_participant(store: Store, code: str, notes: str) -> ParticipantView:
    if store.db.execute("SELECT 1 FROM participants WHERE code = ?", [code]).fetchone():
        raise ActionError(409, f"participant code {code!r} already exists")
    store.conn.execute(
        "INSERT INTO participants (code, notes, created_at) VALUES (?, ?, ?)", [code, notes, time.time()]
    )
    return participants_by_code(store, code)


def participants_by_code(store: Store, code: str) -> ParticipantView:
    return ParticipantView(
        **_one(
            store,
            "SELECT id, code, notes, created_at FROM participants WHERE code = ?",
            [code],
            f"participant {code!r}",
        )
    )


# ------------------------------------------------------------ sessions and stages


def session_view(store: Store, session_id: int) -> SessionView:
    row = _one(
        store,
        "SELECT s.*, p.code AS participant_code FROM sessions s LEFT JOIN participants p"
        " ON p.id = s.participant_id WHERE s.id = ?",
        [session_id],
        f"session {session_id}",
    )
    stages = [
        StageView(**r)
        for r in list(
            store.db.query(
                "SELECT name, kind, start_time_s, end_time_s FROM stages WHERE session_id = ? ORDER BY id",
                [session_id],
            )
        )
    ]
    current = stages[-1] if stages and stages[-1].end_time_s is None else None
    return SessionView(
        id=row["id"],
        participant_code=row["participant_code"],
        condition=row["condition"],
        robot_id=row["robot_id"],
        model_version=row["model_version"],
        source=row["source"],
        started_at=row["started_at"],
        ended_at=row["ended_at"],
        stages=stages,
        current_stage=current,
    )


def sessions(store: Store, active_only: bool = False) -> list[SessionView]:
    where = "WHERE ended_at IS NULL AND source = 'live'" if active_only else ""
    ids = [r[0] for r in store.db.execute(f"SELECT id FROM sessions {where} ORDER BY id").fetchall()]
    return [session_view(store, i) for i in ids]


def open_session(
    store: Store, participant_code: str, condition: str, robot_id: str, model_version: str | None, notes: str
) -> tuple[int, float]:
    """Ends the robot's open session (if any) and starts a new one. Durable writer."""
    from server import live_record as rec

    participant_id = ensure_participant(store, participant_code)
    for old_id, started in store.db.execute(
        "SELECT id, started_at FROM sessions WHERE robot_id = ? AND source = 'live' AND ended_at IS NULL",
        [robot_id],
    ).fetchall():
        rec.end_live_session(store, old_id, time.time() - started)
    return rec.start_live_session(store, robot_id, condition, participant_id, model_version, notes)


def advance_stage(store: Store, session_id: int, name: str, time_s: float) -> None:
    meta = _one(store, "SELECT ended_at FROM sessions WHERE id = ?", [session_id], f"session {session_id}")
    if meta["ended_at"] is not None:
        raise ActionError(409, f"session {session_id} has ended")
    store.conn.execute(
        "UPDATE stages SET end_time_s = ? WHERE session_id = ? AND end_time_s IS NULL", [time_s, session_id]
    )
    kind = "pause" if name in PAUSE_STAGES else "task"
    store.conn.execute(
        "INSERT INTO stages (session_id, name, kind, start_time_s) VALUES (?, ?, ?, ?)",
        [session_id, name, kind, time_s],
    )
    store.conn.execute(
        "INSERT INTO events (session_id, created_at, time_s, kind, details) VALUES (?, ?, ?, 'stage', ?)",
        [session_id, time.time(), time_s, as_json({"name": name, "kind": kind})],
    )


# ------------------------------------------------------------ episodes, annotations, proposals, decisions


def _annotation(row: dict) -> AnnotationView:
    return AnnotationView(**{**row, "errors": json.loads(row["errors"])})


def latest_annotations(store: Store, session_ids: list[int]) -> list[AnnotationView]:
    if not session_ids:
        return []
    marks = ", ".join("?" * len(session_ids))
    rows = list(
        store.db.query(
            f"SELECT a.* FROM annotations a JOIN (SELECT session_id, episode, max(revision) r FROM annotations"
            f" WHERE session_id IN ({marks}) GROUP BY session_id, episode) m ON a.session_id = m.session_id"
            f" AND a.episode = m.episode AND a.revision = m.r ORDER BY a.session_id, a.episode",
            session_ids,
        )
    )
    return [_annotation(r) for r in rows]


def annotation_history(store: Store, session_id: int, episode: int) -> list[AnnotationView]:
    session_view(store, session_id)  # 404 for an unknown session
    rows = list(
        store.db.query(
            "SELECT * FROM annotations WHERE session_id = ? AND episode = ? ORDER BY revision",
            [session_id, episode],
        )
    )
    return [_annotation(r) for r in rows]


def add_annotation(
    store: Store, session_id: int, episode: int, update: AnnotationIn, author: str, person: str | None = None
) -> AnnotationView:
    """Durable writer: a new revision = the latest one with the given fields replaced. The observer's type
    becomes the episode's `handover_type`."""
    session_view(store, session_id)
    history = annotation_history(store, session_id, episode)
    base = (
        history[-1].model_dump()
        if history
        else {"quality": None, "handover_type": None, "errors": [], "notes": "", "notes_time_s": None}
    )
    fields = {k: v for k, v in update.model_dump(exclude_unset=True).items() if v is not None}
    merged = {**base, **fields}
    revision = (history[-1].revision + 1) if history else 1
    enum_text = lambda v: getattr(v, "value", v)  # noqa: E731
    cur = store.conn.execute(
        "INSERT INTO annotations (session_id, episode, revision, quality, handover_type, errors, notes, notes_time_s,"
        " author, person, created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
        [
            session_id,
            episode,
            revision,
            enum_text(merged["quality"]),
            enum_text(merged["handover_type"]),
            as_json([enum_text(e) for e in merged["errors"]]),
            merged["notes"],
            merged["notes_time_s"],
            author,
            person,
            time.time(),
        ],
    )
    if merged["handover_type"] is not None:
        store.conn.execute(
            "UPDATE episodes SET handover_type = ? WHERE session_id = ? AND number = ?",
            [enum_text(merged["handover_type"]), session_id, episode],
        )
    return _annotation(_one(store, "SELECT * FROM annotations WHERE id = ?", [cur.lastrowid], "annotation"))


def episodes(store: Store, session_ids: list[int]) -> list[EpisodeView]:
    if not session_ids:
        return []
    latest = {(a.session_id, a.episode): a for a in latest_annotations(store, session_ids)}
    marks = ", ".join("?" * len(session_ids))
    rows = list(
        store.db.query(
            f"SELECT session_id, number, start_time_s, end_time_s, handover_type, otp, length_s, pause_work_s,"
            f" pause_storage_s, mode, modes FROM episodes WHERE session_id IN ({marks}) ORDER BY session_id, number",
            session_ids,
        )
    )
    return [EpisodeView(**r, annotation=latest.get((r["session_id"], r["number"]))) for r in rows]


def proposals(store: Store, session_id: int) -> list[ProposalView]:
    rows = list(
        store.db.query(
            "SELECT p.*, s.robot_id FROM proposals p JOIN sessions s ON s.id = p.session_id"
            " WHERE p.session_id = ? ORDER BY p.created_at",
            [session_id],
        )
    )
    return [_proposal(r) for r in rows]


def proposal(store: Store, proposal_id: str) -> ProposalView:
    return _proposal(
        _one(
            store,
            "SELECT p.*, s.robot_id FROM proposals p JOIN sessions s ON s.id = p.session_id WHERE p.id = ?",
            [proposal_id],
            f"proposal {proposal_id!r}",
        )
    )


def _proposal(r: dict) -> ProposalView:
    auto = r["mode"] == "auto"
    return ProposalView(
        id=r["id"],
        robot_id=r["robot_id"],
        session_id=r["session_id"],
        decision_point=r["decision_point"],
        primitive=r["primitive"],
        otp=r["otp"],
        confidence=r["confidence"] or 0.0,
        probabilities=json.loads(r["probabilities"]),
        model_version=r["model_version"],
        mode=r["mode"],
        created_at=r["created_at"],
        expires_at=None if auto else r["expires_at"],
        execute_at=r["expires_at"] if auto else None,
        status=r["status"],
        resolved_at=r["resolved_at"],
    )


def decisions(store: Store, session_id: int) -> list[DecisionView]:
    rows = list(
        store.db.query(
            "SELECT id, session_id, proposal_id, created_at, actor, person, mode, action, proposed_primitive,"
            " proposed_otp, executed_primitive, executed_otp, reaction_time_s FROM decisions WHERE session_id = ? ORDER BY id",
            [session_id],
        )
    )
    return [DecisionView(**r) for r in rows]

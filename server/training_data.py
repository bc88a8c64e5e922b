"""The study record -> decision logs (`policy.decision_log`), the plain data retraining reads.

For each session: its FACT rows (`frames`, what the robot did and saw), its
decisions joined with the proposals they answered (decision point, the time
the policy proposed), and the newest observer label of each episode.
Imported FACT sessions have no decisions; their robot state is their label.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterable

from policy.decision_log import DecisionLog, EpisodeLabel, LoggedDecision
from server.fact_io import load_fact_session
from server.store import Store, StoreError


def resolve_sessions(store: Store, selectors: Iterable[str] | None) -> list[int]:
    """Session ids from selectors: an id ("12"), a range ("3-7"), or a participant code ("p07").

    No selectors: every session that has frames, in id order.
    """
    with_frames = [
        r["session_id"]
        for r in list(store.db.query("SELECT DISTINCT session_id FROM frames ORDER BY session_id"))
    ]
    if not selectors:
        if not with_frames:
            raise StoreError(
                f"{store.path}: no session has frames (import FACT files or record sessions first)"
            )
        return with_frames
    chosen: list[int] = []
    for item in selectors:
        text = str(item).strip()
        if text.isdigit():
            ids = [int(text)]
        elif "-" in text and all(part.isdigit() for part in text.split("-", 1)):
            lo, hi = (int(part) for part in text.split("-", 1))
            ids = [i for i in with_frames if lo <= i <= hi]
        else:
            ids = [
                r["id"]
                for r in list(
                    store.db.query(
                        "SELECT s.id FROM sessions s JOIN participants p ON p.id = s.participant_id"
                        " WHERE p.code = ? ORDER BY s.id",
                        [text],
                    )
                )
            ]
            if not ids:
                raise StoreError(f"no session or participant {text!r} in {store.path}")
        for session_id in ids:
            if session_id not in with_frames:
                raise StoreError(f"session {session_id} has no frames to learn from")
            if session_id not in chosen:
                chosen.append(session_id)
    return chosen


def _decisions(store: Store, session_id: int) -> list[LoggedDecision]:
    out = []
    for r in list(
        store.db.query(
            "SELECT d.time_s, d.action, d.proposal_id, d.proposed_primitive, d.proposed_otp, d.executed_primitive,"
            " d.executed_otp, d.details, p.decision_point, p.time_s AS proposal_time_s"
            " FROM decisions d LEFT JOIN proposals p ON p.id = d.proposal_id"
            " WHERE d.session_id = ? ORDER BY d.time_s, d.id",
            [session_id],
        )
    ):
        point = r["decision_point"]
        if point is None:  # a manual primitive may name its decision point in details
            try:
                point = json.loads(r["details"] or "{}").get("decision_point")
            except (json.JSONDecodeError, AttributeError):
                point = None
        out.append(
            LoggedDecision(
                time_s=float(r["time_s"]),
                action=str(r["action"]),
                decision_point=point,
                proposed_primitive=r["proposed_primitive"],
                proposed_otp=r["proposed_otp"],
                executed_primitive=r["executed_primitive"],
                executed_otp=r["executed_otp"],
                proposal_id=r["proposal_id"],
                proposal_time_s=r["proposal_time_s"],
            )
        )
    return out


def _annotations(store: Store, session_id: int) -> dict[int, EpisodeLabel]:
    out: dict[int, EpisodeLabel] = {}
    for r in list(
        store.db.query(
            "SELECT episode, quality, errors FROM annotations a WHERE session_id = ? AND revision ="
            " (SELECT max(revision) FROM annotations b WHERE b.session_id = a.session_id AND b.episode = a.episode)",
            [session_id],
        )
    ):
        try:
            errors = tuple(json.loads(r["errors"] or "[]"))
        except json.JSONDecodeError:
            errors = ()
        out[int(r["episode"])] = EpisodeLabel(int(r["episode"]), r["quality"], errors)
    return out


def decision_log(store: Store, session_id: int) -> DecisionLog:
    meta = list(
        store.db.query(
            "SELECT s.id, s.model_version, p.code FROM sessions s LEFT JOIN participants p ON p.id = s.participant_id"
            " WHERE s.id = ?",
            [session_id],
        )
    )
    if not meta:
        raise StoreError(f"no session with id {session_id}")
    return DecisionLog(
        session=load_fact_session(store, session_id),
        decisions=_decisions(store, session_id),
        annotations=_annotations(store, session_id),
        participant=meta[0]["code"] or "",
        session_ref=f"db:{session_id}",
        model_version=meta[0]["model_version"],
    )


def decision_logs(store: Store, selectors: Iterable[str] | None = None) -> list[DecisionLog]:
    return [decision_log(store, session_id) for session_id in resolve_sessions(store, selectors)]


def register_model(store: Store, bundle, participant_code: str | None = None) -> None:
    """Record a new bundle in `models` (parent, path, fingerprint, manifest; participant for personalised ones)."""
    manifest = bundle.manifest
    participant_id = None
    if participant_code:
        found = list(store.db.query("SELECT id FROM participants WHERE code = ?", [participant_code]))
        participant_id = found[0]["id"] if found else None
    parent = manifest.parent_version
    if parent and not list(store.db.query("SELECT version FROM models WHERE version = ?", [parent])):
        parent = (
            None  # the parent was never registered here (e.g. the shipped default): keep it in the manifest
        )
    store.db.execute(
        "INSERT OR IGNORE INTO models (version, parent, path, fingerprint, participant_id, manifest, created_at)"
        " VALUES (?, ?, ?, ?, ?, ?, ?)",
        [
            manifest.version_id,
            parent,
            str(bundle.path),
            manifest.training_data.get("fingerprint", ""),
            participant_id,
            json.dumps(manifest.model_dump()),
            time.time(),
        ],
    )


def participant_logs(
    store: Store, code: str, selectors: Iterable[str] | None = None
) -> tuple[list[DecisionLog], list[int | None]]:
    """A participant's sessions with frames (or the `selectors` among them), in order, and for each the first
    episode not to learn from (`policy.personalise.adaptation_set`'s `before_episode`): None for an ended
    session, the first episode not yet ended in a session still being recorded. Raises `StoreError` for an
    unknown participant, a selected session of someone else, or no finished episode at all."""
    found = list(store.db.query("SELECT id FROM participants WHERE code = ?", [code]))
    if not found:
        raise StoreError(f"no participant {code!r} in {store.path}")
    own = {
        r["id"]: r["ended_at"]
        for r in store.db.query(
            "SELECT id, ended_at FROM sessions WHERE participant_id = ? AND EXISTS"
            " (SELECT 1 FROM frames f WHERE f.session_id = sessions.id) ORDER BY id",
            [found[0]["id"]],
        )
    }
    chosen = resolve_sessions(store, selectors) if selectors else list(own)
    others = [i for i in chosen if i not in own]
    if others:
        raise StoreError(f"session(s) {', '.join(map(str, others))} are not sessions of participant {code!r}")
    logs, limits, finished = [], [], 0
    for session_id in chosen:
        log = decision_log(store, session_id)
        episodes = sorted(set(log.session.episode.tolist()))
        limit = None
        if own[session_id] is None:  # still being recorded: only the episodes that have ended
            ended = dict(
                store.db.execute(
                    "SELECT number, end_time_s IS NOT NULL FROM episodes WHERE session_id = ?", [session_id]
                ).fetchall()
            )
            limit = next((e for e in episodes if not ended.get(e)), None)
        finished += len([e for e in episodes if limit is None or e < limit])
        logs.append(log)
        limits.append(limit)
    if not finished:
        raise StoreError(
            f"participant {code!r} has no finished episode with recorded frames in {store.path} "
            "(personalise once an episode of theirs has ended)"
        )
    return logs, limits

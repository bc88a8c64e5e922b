"""The part of the study record a report needs, read once into plain dataclasses (no SQLite past here)."""

from __future__ import annotations

import json
import re
from collections.abc import Iterable
from dataclasses import dataclass, field

from server.store import Store, StoreError


@dataclass
class EpisodeRecord:
    number: int
    start_time_s: float
    end_time_s: float | None
    handover_type: str | None  # the observer's type where labelled, else the FACT rule's
    otp: str | None
    length_s: float | None
    pause_work_s: float | None
    pause_storage_s: float | None
    quality: str | None = None  # the observer's latest label
    errors: list[str] = field(default_factory=list)
    labelled: bool = False


@dataclass
class ProposalRecord:
    id: str
    time_s: float
    primitive: str
    otp: str | None
    status: str
    mode: str
    model_version: str | None


@dataclass
class DecisionRecord:
    time_s: float
    actor: str
    action: str
    proposal_id: str | None
    proposed_primitive: str | None
    proposed_otp: str | None
    executed_primitive: str | None
    executed_otp: str | None
    reaction_time_s: float | None


@dataclass
class AnswerRecord:
    stage: str
    instrument: str
    scale: str
    item: str
    value: float


@dataclass
class SessionRecord:
    id: int
    participant: str
    condition: str
    duration_s: float
    model_versions: dict[
        str, int
    ]  # version -> predictions made with it (the session's own version: 0 if none)
    episodes: list[EpisodeRecord] = field(default_factory=list)
    proposals: list[ProposalRecord] = field(default_factory=list)
    decisions: list[DecisionRecord] = field(default_factory=list)
    answers: list[AnswerRecord] = field(default_factory=list)

    def episode_of(self, time_s: float, primitive: str | None) -> int | None:
        """The episode an action belongs to. An APPROACH starts the next episode (which the record opens
        when the robot sets off, just after the decision), anything else the episode running then."""
        if primitive == "APPROACH":
            return next((e.number for e in self.episodes if e.start_time_s >= time_s - 1e-9), None)
        return self.episode_at(time_s)

    def episode_at(self, time_s: float) -> int | None:
        """The episode running at a session time (the last one started at or before it)."""
        current = None
        for e in self.episodes:
            if e.start_time_s <= time_s + 1e-9:
                current = e.number
        return current


def select_sessions(store: Store, selectors: Iterable[str] | None) -> list[int]:
    """Session ids from selectors: an id ("12"), a range ("3-7"), a participant code ("P07") or a
    condition ("auto", "assist", "teleop", "imported"). None or empty: every session."""
    every = [r["id"] for r in list(store.db.query("SELECT id FROM sessions ORDER BY id"))]
    if not selectors:
        if not every:
            raise StoreError(f"{store.path}: no sessions in the study record")
        return every
    by_name = list(
        store.db.query(
            "SELECT s.id, s.condition, p.code FROM sessions s LEFT JOIN participants p"
            " ON p.id = s.participant_id ORDER BY s.id"
        )
    )
    chosen: list[int] = []
    for item in selectors:
        text = str(item).strip()
        span = re.fullmatch(r"(\d+)(?:-(\d+))?", text)
        if span:  # an id or a range of ids
            lo, hi = int(span[1]), int(span[2] or span[1])
            ids = [i for i in every if lo <= i <= hi]
        else:
            ids = [r["id"] for r in by_name if text in (r["code"], r["condition"])]
        if not ids:
            raise StoreError(f"no session, participant or condition {text!r} in {store.path}")
        chosen += [i for i in ids if i not in chosen]
    return chosen


def _duration(store: Store, session_id: int, meta: dict) -> float:
    ends = [meta["ended_at"] - meta["started_at"]] if meta["ended_at"] is not None else []
    for sql in (
        "SELECT max(time_s) FROM frames WHERE session_id = ?",
        "SELECT max(coalesce(end_time_s, start_time_s)) FROM episodes WHERE session_id = ?",
    ):
        value = store.db.execute(sql, [session_id]).fetchone()[0]
        if value is not None:
            ends.append(float(value))
    return max(ends, default=0.0)


def _episodes(store: Store, session_id: int) -> list[EpisodeRecord]:
    labels = {}
    for r in list(
        store.db.query(
            "SELECT a.episode, a.quality, a.handover_type, a.errors FROM annotations a JOIN"
            " (SELECT episode, max(revision) r FROM annotations WHERE session_id = ? GROUP BY episode) m"
            " ON a.episode = m.episode AND a.revision = m.r WHERE a.session_id = ?",
            [session_id, session_id],
        )
    ):
        labels[r["episode"]] = r
    out = []
    for r in list(
        store.db.query(
            "SELECT number, start_time_s, end_time_s, handover_type, otp, length_s, pause_work_s,"
            " pause_storage_s FROM episodes WHERE session_id = ? ORDER BY number",
            [session_id],
        )
    ):
        label = labels.get(r["number"])
        episode = EpisodeRecord(**r)
        if label is not None:
            episode.quality = label["quality"]
            episode.errors = list(json.loads(label["errors"]))
            episode.handover_type = label["handover_type"] or episode.handover_type
            episode.labelled = label["quality"] is not None
        out.append(episode)
    return out


def _answers(store: Store, session_id: int) -> list[AnswerRecord]:
    has = store.db.execute("SELECT 1 FROM sqlite_master WHERE name = 'questionnaire_answers'").fetchone()
    if not has:
        return []
    return [
        AnswerRecord(**r)
        for r in list(
            store.db.query(
                "SELECT stage, instrument, scale, item, value FROM questionnaire_answers WHERE session_id = ?"
                " ORDER BY id",
                [session_id],
            )
        )
    ]


def load_session(store: Store, session_id: int) -> SessionRecord:
    metas = list(
        store.db.query(
            "SELECT s.*, p.code AS participant FROM sessions s LEFT JOIN participants p"
            " ON p.id = s.participant_id WHERE s.id = ?",
            [session_id],
        )
    )
    if not metas:
        raise StoreError(f"no session {session_id} in {store.path}")
    meta = metas[0]
    versions: dict[str, int] = {}
    if meta["model_version"]:
        versions[meta["model_version"]] = 0
    for r in list(
        store.db.query(
            "SELECT model_version v, count(*) n FROM predictions WHERE session_id = ?"
            " GROUP BY model_version ORDER BY min(id)",
            [session_id],
        )
    ):
        versions[r["v"]] = int(r["n"])
    return SessionRecord(
        id=session_id,
        participant=meta["participant"] or "-",
        condition=meta["condition"],
        duration_s=_duration(store, session_id, meta),
        model_versions=versions,
        episodes=_episodes(store, session_id),
        proposals=[
            ProposalRecord(**r)
            for r in list(
                store.db.query(
                    "SELECT id, time_s, primitive, otp, status, mode, model_version FROM proposals"
                    " WHERE session_id = ? ORDER BY time_s, created_at",
                    [session_id],
                )
            )
        ],
        decisions=[
            DecisionRecord(**r)
            for r in list(
                store.db.query(
                    "SELECT time_s, actor, action, proposal_id, proposed_primitive, proposed_otp, executed_primitive,"
                    " executed_otp, reaction_time_s FROM decisions WHERE session_id = ? ORDER BY id",
                    [session_id],
                )
            )
        ],
        answers=_answers(store, session_id),
    )


def load_record(store: Store, selectors: Iterable[str] | None = None) -> list[SessionRecord]:
    return [load_session(store, i) for i in select_sessions(store, selectors)]

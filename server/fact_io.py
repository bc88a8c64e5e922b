"""FACT sessions in and out of the study record.

Import: one transaction per file, so a bad file imports nothing. Values go in
as float64 (REAL columns and float64 blobs) with the rare non-canonical cell
texts kept verbatim, so export reproduces the file's rows exactly.
"""

from __future__ import annotations

import itertools
import json
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from migrations.m001_study_record import ROBOT_STATE_COLUMNS
from policy.episodes import summarise_episodes
from policy.fact_csv import (
    CHUNK_ROWS,
    THREADS,
    HeaderStyle,
    read_file_bytes,
    start_reading,
    write_fact_chunks,
)
from policy.fact_schema import CATEGORICAL_COLUMNS, MISSING_CODE, NUMERIC_INDEX, Quality
from policy.fact_session import POSE_SLICE, FactSession
from server.store import Store, StoreError

N_ROBOT = len(ROBOT_STATE_COLUMNS)  # numeric columns 8-27
EMOTION_SLICE = slice(N_ROBOT, NUMERIC_INDEX["nose (x)"])  # columns 28-47
CATEGORY_SQL = ("status", "handover_quality", "handover_type", "arm_status", "base_status", "handover_status")
FRAME_COLUMNS = (
    "session_id",
    "step",
    "time_s",
    "episode",
    *CATEGORY_SQL,
    *ROBOT_STATE_COLUMNS,
    "emotion",
    "pose",
    "verbatim",
)


def participant_code_from_name(name: str) -> str:
    """`p1_2022-07-25` -> `p1`: the published files start with the participant's code."""
    return name.split("_", 1)[0] or name


def ensure_participant(store: Store, code: str) -> int:
    found = store.db.execute("SELECT id FROM participants WHERE code = ?", [code]).fetchone()
    if found:
        return found[0]
    cur = store.db.execute("INSERT INTO participants (code, created_at) VALUES (?, ?)", [code, time.time()])
    return cur.lastrowid


def import_fact_file(store: Store, path: str | Path, participant_code: str | None = None) -> int:
    """Import one FACT CSV as a session; returns the new session id. Raises FactFormatError for a bad file.

    The file is parsed in pieces on two threads while earlier pieces are
    inserted, all in one transaction: a bad row anywhere rolls back everything.
    The search for non-canonical cell texts runs last on the pool, during the
    inserts; the few it finds are written at the end.
    """
    data = read_file_bytes(path)
    with ThreadPoolExecutor(THREADS) as pool:
        source, chunks = start_reading(data, Path(path).stem, str(path), pool)  # a bad header raises here
        code = participant_code or participant_code_from_name(source.name)
        with store.db.atomic():  # one transaction: all or nothing
            participant_id = ensure_participant(store, code)
            session_id = store.db.execute(
                "INSERT INTO sessions (participant_id, condition, source, source_name, fact_header,"
                " fact_line_terminator, started_at, ended_at) VALUES (?, 'imported', 'import', ?, ?, ?, ?, ?)",
                [
                    participant_id,
                    source.name,
                    source.header_line,
                    source.line_terminator,
                    time.time(),
                    time.time(),
                ],
            ).lastrowid
            parts, step = [], 0
            for chunk in chunks:
                insert_frames(store, session_id, chunk.session, first_step=step)
                parts.append((step, chunk))
                step += len(chunk.session)
            for first_step, chunk in parts:
                chunk.session.verbatim = chunk.verbatim.result()
                update_verbatim(store, session_id, chunk.session.verbatim, first_step)
            insert_episode_summaries(
                store, session_id, FactSession.concat([chunk.session for _, chunk in parts])
            )
    return session_id


def _verbatim_json(verbatim: dict[tuple[int, int], str]) -> dict[int, str]:
    by_row: dict[int, dict[str, str]] = {}
    for (row, col), text in verbatim.items():
        by_row.setdefault(row, {})[str(col)] = text
    return {row: json.dumps(cells, sort_keys=True) for row, cells in by_row.items()}


def update_verbatim(
    store: Store, session_id: int, verbatim: dict[tuple[int, int], str], first_step: int = 0
) -> None:
    store.conn.executemany(
        "UPDATE frames SET verbatim = ? WHERE session_id = ? AND step = ?",
        [(text, session_id, first_step + row) for row, text in _verbatim_json(verbatim).items()],
    )


def insert_frames(store: Store, session_id: int, session: FactSession, first_step: int = 0) -> None:
    n = len(session)
    lookups = [[m.value for m in enum] + [None] for _, enum in CATEGORICAL_COLUMNS]
    categories = [
        [lookup[c] for c in session.categories[:, k].tolist()] for k, lookup in enumerate(lookups)
    ]  # -1 indexes the trailing None (N/A)
    robot = [session.numeric[:, k].tolist() for k in range(N_ROBOT)]
    emotion = np.ascontiguousarray(session.numeric[:, EMOTION_SLICE])
    pose = np.ascontiguousarray(session.pose)
    verbatim: list[str | None] = [None] * n
    for row, text in _verbatim_json(session.verbatim).items():
        verbatim[row] = text
    rows = zip(
        [session_id] * n,
        range(first_step, first_step + n),
        session.time.tolist(),
        session.episode.tolist(),
        *categories,
        *robot,
        [r.tobytes() for r in emotion],
        [r.tobytes() for r in pose],
        verbatim,
    )
    placeholders = ", ".join("?" * len(FRAME_COLUMNS))
    store.conn.executemany(f"INSERT INTO frames ({', '.join(FRAME_COLUMNS)}) VALUES ({placeholders})", rows)


def insert_episode_summaries(store: Store, session_id: int, session: FactSession) -> None:
    for ep in summarise_episodes(session):
        store.db.execute(
            "INSERT INTO episodes (session_id, number, start_time_s, end_time_s, handover_type, otp, length_s,"
            " pause_work_s, pause_storage_s) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            [session_id, ep.number, ep.start_time_s, ep.end_time_s, ep.handover_type, ep.otp, ep.length_s,
             ep.pause_work_s, ep.pause_storage_s],
        )  # fmt: skip
        if ep.quality in (Quality.GOOD.value, Quality.BAD.value) or ep.handover_type:
            store.db.execute(
                "INSERT INTO annotations (session_id, episode, revision, quality, handover_type, author, created_at)"
                " VALUES (?, ?, 1, ?, ?, 'fact-import', ?)",
                [session_id, ep.number, ep.quality, ep.handover_type, time.time()],
            )


def load_fact_session(store: Store, session_id: int) -> FactSession:
    """Rebuild a session's FACT rows from `frames`."""
    meta = store.session(session_id)
    rows = store.db.execute(_FRAMES_QUERY, [session_id]).fetchall()
    if not rows:
        raise StoreError(f"session {session_id} has no frames to export")
    return _session_from_frames(meta, rows)


def iter_fact_chunks(store: Store, session_id: int, chunk_rows: int = CHUNK_ROWS) -> Iterator[FactSession]:
    """A session's FACT rows as consecutive chunks, read from one cursor as the consumer asks."""
    meta = store.session(session_id)
    cursor = store.db.execute(_FRAMES_QUERY, [session_id])
    rows = cursor.fetchmany(chunk_rows)
    if not rows:
        raise StoreError(f"session {session_id} has no frames to export")
    while rows:
        yield _session_from_frames(meta, rows)
        rows = cursor.fetchmany(chunk_rows)


_FRAMES_QUERY = f"SELECT {', '.join(FRAME_COLUMNS[2:])} FROM frames WHERE session_id = ? ORDER BY step"


def _session_from_frames(meta: dict, rows: list[tuple]) -> FactSession:
    cols = list(zip(*rows))
    session = FactSession.empty(meta["source_name"] or f"session{meta['id']}", len(rows))
    session.time = np.array(cols[0], np.float64)
    session.episode = np.array(cols[1], np.int64)
    for k, (_, enum) in enumerate(CATEGORICAL_COLUMNS):
        code_of = {m.value: m.code for m in enum}
        session.categories[:, k] = [code_of[t] if t is not None else MISSING_CODE for t in cols[2 + k]]
    base = 2 + len(CATEGORICAL_COLUMNS)
    session.numeric[:, :N_ROBOT] = np.array(cols[base : base + N_ROBOT], np.float64).T
    blob = base + N_ROBOT
    session.numeric[:, EMOTION_SLICE] = np.frombuffer(b"".join(cols[blob]), np.float64).reshape(len(rows), -1)
    session.numeric[:, POSE_SLICE] = np.frombuffer(b"".join(cols[blob + 1]), np.float64).reshape(
        len(rows), -1
    )
    for row, cells in enumerate(cols[blob + 2]):
        if cells:
            for col, text in json.loads(cells).items():
                session.verbatim[(row, int(col))] = text
    if meta["fact_header"]:
        session.header_line = meta["fact_header"]
    session.line_terminator = meta["fact_line_terminator"]
    return session


def export_fact_file(
    store: Store, session_id: int, out: str | Path, header: HeaderStyle | str = HeaderStyle.QUIRKY
) -> Path:
    """Write a session as FACT; frames are read in chunks while earlier chunks are formatted."""
    chunks = iter_fact_chunks(store, session_id)
    first = next(chunks)  # raises StoreError before any file is created
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_fact_chunks(itertools.chain([first], chunks), out, header=header)
    return out

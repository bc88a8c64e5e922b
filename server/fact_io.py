"""FACT sessions in and out of the study record.

Import: one transaction per file, so a bad file imports nothing. Values go in
as float64 (REAL columns and float64 blobs) with the rare non-canonical cell
texts kept verbatim, so export reproduces the file's rows exactly.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import os
import secrets
import time
from collections.abc import Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from migrations.m001_study_record import ROBOT_STATE_COLUMNS
from policy.episodes import summarise_episodes
from policy.fact_csv import (
    CHUNK_ROWS,
    THREADS,
    FactFormatError,
    HeaderStyle,
    read_file_bytes,
    start_reading,
    write_fact_chunks,
)
from policy.fact_schema import CATEGORICAL_COLUMNS, FIRST_NUMERIC, MISSING_CODE, NUMERIC_INDEX, Quality
from policy.fact_session import POSE_SLICE, FactSession
from server.store import Store, StoreError

N_ROBOT = len(ROBOT_STATE_COLUMNS)  # numeric columns 8-27
EMOTION_SLICE = slice(N_ROBOT, NUMERIC_INDEX["nose (x)"])  # columns 28-47
# FACT columns stored in SQLite REAL columns: `time (s)` and the robot state. SQLite writes an
# integral REAL as an integer, so -0.0 comes back as 0.0; those cells are kept as text (verbatim).
_ROBOT_FILE_COLUMNS = np.arange(N_ROBOT) + FIRST_NUMERIC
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


class DuplicateImport(FactFormatError):
    """The file's exact bytes were imported before (`sessions.source_sha256`)."""


def import_fact_file(
    store: Store, path: str | Path, participant_code: str | None = None, allow_duplicate: bool = False
) -> int:
    """Import one FACT CSV as a session; returns the new session id. Raises FactFormatError for a bad file.

    The file is parsed in pieces on two threads while earlier pieces are
    inserted, all in one transaction: a bad row anywhere rolls back everything.
    The search for non-canonical cell texts and the content hash run on the
    pool during the inserts; the few cells it finds are written at the end. A
    file whose bytes were imported before is refused (DuplicateImport) unless
    `allow_duplicate`; a file with a header and no rows is refused.
    """
    data = read_file_bytes(path)
    with ThreadPoolExecutor(THREADS) as pool:
        source, chunks = start_reading(data, Path(path).stem, str(path), pool)  # a bad header raises here
        digest = pool.submit(lambda: hashlib.sha256(data).hexdigest())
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
                insert_frames(store, session_id, chunk.session, first_step=step, with_verbatim=False)
                parts.append((step, chunk))
                step += len(chunk.session)
            if step == 0:
                raise FactFormatError(str(path), "no data rows (the file has only a header)", line=2)
            _refuse_duplicate(store, str(path), digest.result(), allow_duplicate)
            store.db.execute(
                "UPDATE sessions SET source_sha256 = ?, fact_final_newline = ? WHERE id = ?",
                [digest.result(), int(source.final_newline), session_id],
            )
            for first_step, chunk in parts:
                chunk.session.verbatim = chunk.verbatim.result()
                update_verbatim(store, session_id, stored_verbatim(chunk.session), first_step)
            insert_episode_summaries(
                store, session_id, FactSession.concat([chunk.session for _, chunk in parts])
            )
    return session_id


def _refuse_duplicate(store: Store, path: str, digest: str, allow_duplicate: bool) -> None:
    if allow_duplicate:
        return
    earlier = store.db.execute(
        "SELECT id, source_name FROM sessions WHERE source_sha256 = ? ORDER BY id LIMIT 1", [digest]
    ).fetchone()
    if earlier:
        raise DuplicateImport(
            path,
            f"already imported as session {earlier[0]} ({earlier[1]}, same content, sha256 {digest[:12]}...);"
            " --allow-duplicate imports it again",
        )


def stored_verbatim(session: FactSession) -> dict[tuple[int, int], str]:
    """The cells kept as text in `frames.verbatim`: the file's non-canonical texts, and signed zeros in
    the REAL columns (SQLite would give them back as 0.0)."""
    real = np.column_stack([session.time, session.numeric[:, :N_ROBOT]])
    rows, cols = np.nonzero((real == 0) & np.signbit(real))
    if len(rows) == 0:
        return session.verbatim
    file_columns = np.concatenate([[1], _ROBOT_FILE_COLUMNS])[cols]
    return {**{(r, c): "-0.0" for r, c in zip(rows.tolist(), file_columns.tolist())}, **session.verbatim}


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


def insert_frames(
    store: Store, session_id: int, session: FactSession, first_step: int = 0, with_verbatim: bool = True
) -> None:
    """Insert a session's rows; `with_verbatim=False` leaves `verbatim` for `update_verbatim` later."""
    n = len(session)
    lookups = [[m.value for m in enum] + [None] for _, enum in CATEGORICAL_COLUMNS]
    categories = [
        [lookup[c] for c in session.categories[:, k].tolist()] for k, lookup in enumerate(lookups)
    ]  # -1 indexes the trailing None (N/A)
    robot = [session.numeric[:, k].tolist() for k in range(N_ROBOT)]
    emotion = np.ascontiguousarray(session.numeric[:, EMOTION_SLICE])
    pose = np.ascontiguousarray(session.pose)
    verbatim: list[str | None] = [None] * n
    for row, text in _verbatim_json(stored_verbatim(session) if with_verbatim else {}).items():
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
            [
                session_id,
                ep.number,
                ep.start_time_s,
                ep.end_time_s,
                ep.handover_type,
                ep.otp,
                ep.length_s,
                ep.pause_work_s,
                ep.pause_storage_s,
            ],
        )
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
                if text.startswith("-") and int(col) in _REAL_COLUMNS:
                    _restore_signed_zero(session, row, int(col))
    if meta["fact_header"]:
        session.header_line = meta["fact_header"]
    session.line_terminator = meta["fact_line_terminator"]
    session.final_newline = bool(meta["fact_final_newline"])
    return session


_REAL_COLUMNS = frozenset([1, *_ROBOT_FILE_COLUMNS.tolist()])


def _restore_signed_zero(session: FactSession, row: int, col: int) -> None:
    """A REAL column's -0.0 was read back from SQLite as 0.0: give the value its sign again."""
    if col == 1:
        if session.time[row] == 0:
            session.time[row] = -0.0
    elif session.numeric[row, col - FIRST_NUMERIC] == 0:
        session.numeric[row, col - FIRST_NUMERIC] = -0.0


class OutputPathError(ValueError):
    """An output path that cannot be written; the message names it and why."""


def check_output_path(path: str | Path) -> Path:
    """`path` if a file can be written there: its directory exists and is writable, it is not a directory."""
    path = Path(path)
    if path.is_dir():
        raise OutputPathError(f"{path}: is a directory (name the file to write)")
    parent = path.parent
    if not parent.is_dir():
        why = "is not a directory" if parent.exists() else "does not exist"
        raise OutputPathError(f"{path}: cannot write there, {parent} {why}")
    if not os.access(parent, os.W_OK):
        raise OutputPathError(f"{path}: cannot write there, no write permission in {parent}")
    return path


@contextmanager
def output_files(*targets: Path) -> Iterator[list[Path]]:
    """Temporary files beside `targets`, renamed onto them only if the block succeeds: no partial output."""
    temps: list[Path] = []
    try:
        for target in targets:
            temp = target.with_name(f".{target.name}.{secrets.token_hex(4)}.part")
            temp.open("xb").close()  # the usual permissions (umask), unlike mkstemp's 0600
            temps.append(temp)
        yield temps
        for temp, target in zip(temps, targets):
            os.replace(temp, target)
    finally:
        for temp in temps:
            temp.unlink(missing_ok=True)


def export_fact_file(
    store: Store, session_id: int, out: str | Path, header: HeaderStyle | str = HeaderStyle.QUIRKY
) -> Path:
    """Write a session as FACT; frames are read in chunks while earlier chunks are formatted.

    Raises StoreError (unknown session, no frames) or OutputPathError before any file is created;
    a failure while writing leaves no file behind.
    """
    out = check_output_path(out)
    chunks = iter_fact_chunks(store, session_id)
    first = next(chunks)  # raises StoreError before any file is created
    with output_files(out) as (temp,):
        write_fact_chunks(itertools.chain([first], chunks), temp, header=header)
    return out

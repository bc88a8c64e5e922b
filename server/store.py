"""The study record: one SQLite file, schema from migrations/, WAL mode.

`open_store(path)` applies pending migrations and returns a `Store`. Each
thread that writes opens its own `Store` (sqlite3 connections are not shared
across threads). The live record's writer thread (server/recorder.py) writes
everything through one `durable=True` store (`synchronous=FULL`); decisions,
commands and e-stops reach its journal (server/journal.py) first, so they are
on disk before they are acted on. Other connections (imports, reads) use
`synchronous=NORMAL`.
"""

from __future__ import annotations

import json
import sqlite3
from dataclasses import dataclass
from pathlib import Path

from sqlite_utils import Database
from sqlite_utils.db import NotFoundError

from migrations import MIGRATIONS, SCHEMA_VERSION, migration_names
from server.private_files import make_database_private

STUDY_TABLES = (
    "participants",
    "sessions",
    "stages",
    "episodes",
    "frames",
    "pose_frames",
    "predictions",
    "proposals",
    "decisions",
    "commands",
    "acks",
    "events",
    "annotations",
    "models",
    "questionnaire_answers",
)


class StoreError(Exception):
    """A request the store cannot satisfy (unknown id, conflicting code); the message says which."""


@dataclass
class Store:
    db: Database
    path: str

    @property
    def conn(self) -> sqlite3.Connection:
        return self.db.conn

    def schema_version(self) -> int:
        applied = {m.name for m in MIGRATIONS.applied(self.db)}
        return sum(1 for name in migration_names() if name in applied)

    def counts(self) -> dict[str, int]:
        """Rows per study table (tables an older, unmigrated schema lacks are left out)."""
        present = existing_tables(self)
        return {
            t: self.db.execute(f"SELECT count(*) FROM [{t}]").fetchone()[0]
            for t in STUDY_TABLES
            if t in present
        }

    def integrity_ok(self) -> bool:
        return self.db.execute("PRAGMA integrity_check").fetchone()[0] == "ok"

    def close(self) -> None:
        self.db.close()

    # ------------------------------------------------------------ small helpers used everywhere

    def session(self, session_id: int) -> dict:
        """The `sessions` row (sqlite-utils `table.get`); an unknown id is a StoreError."""
        try:
            return self.db["sessions"].get(session_id)
        except NotFoundError:
            raise StoreError(f"no session with id {session_id!r}") from None


def open_store(path: str | Path, *, durable: bool = False, migrate: bool = True) -> Store:
    """Open (creating if needed) the study database at `path` and bring its schema up to date.

    A path that is not a usable SQLite database (a directory, another kind of file) raises StoreError.
    """
    path = str(path)
    if path != ":memory:":
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        if Path(path).is_dir():
            raise StoreError(f"{path}: is a directory, not a study database")
        make_database_private(path)  # 0600: token hashes and participant data (-wal/-shm follow its mode)
    # Autocommit mode: transactions are explicit (`with store.db.atomic():`), never implicit.
    try:
        conn = sqlite3.connect(path, check_same_thread=False, timeout=30.0, isolation_level=None)
        db = Database(conn)
        if path != ":memory:":
            db.execute("PRAGMA journal_mode=WAL")
        db.execute(f"PRAGMA synchronous={'FULL' if durable else 'NORMAL'}")
        db.execute("PRAGMA foreign_keys=ON")
        db.execute("PRAGMA busy_timeout=30000")
        if migrate:
            MIGRATIONS.apply(db)
    except sqlite3.DatabaseError as exc:
        raise StoreError(f"{path}: not a usable study database ({exc})") from None
    conn.isolation_level = None
    return Store(db=db, path=path)


def open_existing_store(path: str | Path, *, migrate: bool = True) -> Store:
    """`open_store` for commands that only read: a missing database is an error, never created."""
    if not Path(path).is_file():
        raise StoreError(f"no study database at {path} (give --db FILE or set HANDOVER_DATABASE)")
    if not _has_study_schema(path):  # an empty file or another program's database: left untouched
        raise StoreError(f"{path}: not a study database (no handover-console schema in it)")
    return open_store(path, migrate=migrate)  # an older study record is brought up to date, as `serve` does


def _has_study_schema(path: str | Path) -> bool:
    """Whether any of our migrations is recorded in the file, looked at through a read-only connection."""
    try:
        conn = sqlite3.connect(f"{Path(path).resolve().as_uri()}?mode=ro", uri=True)
        try:
            return (
                conn.execute(
                    f"SELECT 1 FROM [{MIGRATIONS.migrations_table}] WHERE migration_set = ? LIMIT 1",
                    [MIGRATIONS.name],
                ).fetchone()
                is not None
            )
        finally:
            conn.close()
    except sqlite3.OperationalError:  # no such table
        return False
    except sqlite3.DatabaseError as exc:  # not SQLite at all
        raise StoreError(f"{path}: not a usable study database ({exc})") from None


def existing_tables(store: Store) -> set[str]:
    return {row[0] for row in store.db.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}


def as_json(value: object) -> str:
    return json.dumps(value, separators=(",", ":"), sort_keys=True)


__all__ = [
    "Store",
    "StoreError",
    "open_store",
    "open_existing_store",
    "as_json",
    "SCHEMA_VERSION",
    "STUDY_TABLES",
]

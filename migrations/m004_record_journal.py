"""004: how far the study record's journal (server/journal.py) has been applied (released; never edit).

One row: `applied_through` is the seq of the last journal entry committed to this
database, written in the same transaction as the entry's rows, so replaying the
journal at start-up applies each entry exactly once.
"""

from __future__ import annotations

from sqlite_utils import Database

from migrations import MIGRATIONS


@MIGRATIONS(name="004_record_journal")
def record_journal(db: Database) -> None:
    db.execute(
        "CREATE TABLE journal_state (id INTEGER PRIMARY KEY CHECK (id = 1), applied_through INTEGER NOT NULL)"
    )
    db.execute("INSERT INTO journal_state (id, applied_through) VALUES (1, 0)")

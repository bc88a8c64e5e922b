"""The study record's journal and writer: entries are safe before SQLite has them, applied once, replayed after
a crash, never lost to a locked database; telemetry is bounded. Real SQLite files; a real second connection
holds the write lock."""

from __future__ import annotations

import asyncio
import sqlite3
import threading
import time

import pytest

from server import live_record as rec
from server.journal import Journal, journal_path, read_entries
from server.recorder import RecordClosed, Recorder
from server.store import open_store


@pytest.fixture
def db(tmp_path):
    path = tmp_path / "study.db"
    store = open_store(path)
    with store.conn:
        rec.start_live_session(store, "r1", "assist", None, None)
    store.close()
    return path


def event(kind: str, session_id: int | None = 1) -> list:
    return rec.event_item(session_id, "r1", 0.0, kind, {})


def kinds(db) -> list[str]:
    with sqlite3.connect(db) as conn:
        return [k for (k,) in conn.execute("SELECT kind FROM events ORDER BY id")]


def applied_through(db) -> int:
    with sqlite3.connect(db) as conn:
        return conn.execute("SELECT applied_through FROM journal_state").fetchone()[0]


def wait_for(predicate, timeout: float = 10.0):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.01)


class WriteLock:
    def __init__(self, db):
        self.conn = sqlite3.connect(db, timeout=10, isolation_level=None, check_same_thread=False)
        self.conn.execute("BEGIN IMMEDIATE")

    def release(self):
        self.conn.execute("ROLLBACK")
        self.conn.close()


def test_journal_entries_read_back_in_order_and_a_torn_last_line_is_skipped(tmp_path):
    journal = Journal(tmp_path / "j")
    assert journal.open(applied_through=0) == []
    first, second = journal.write([event("a")]), journal.write([event("b"), event("c")])
    journal.synced(second.seq).result(5)
    journal.close()
    with open(tmp_path / "j", "ab") as f:
        f.write(b'{"seq": 3, "at": 1.0, "items": [["INSERT')  # a crash inside a write
    entries = read_entries(tmp_path / "j")
    assert [(e.seq, len(e.items)) for e in entries] == [(first.seq, 1), (second.seq, 2)]
    again = Journal(tmp_path / "j")
    assert [e.seq for e in again.open(applied_through=first.seq)] == [second.seq]
    assert again.write([event("d")]).seq == second.seq + 1  # seqs go on after what the file and the db hold
    again.close()


def test_an_entry_is_fsynced_while_another_connection_holds_the_write_lock_and_applied_after(db):
    recorder = Recorder(db, flush_s=0.05).start()
    lock = WriteLock(db)
    try:

        async def journal_during_lock():
            entry = recorder.journal([event("estop")])
            await asyncio.wait_for(recorder.synced(entry), 5)  # the journal's fsync, not SQLite
            return entry

        entry = asyncio.run(journal_during_lock())
        status = recorder.status()
        assert status["pending_journal_entries"] == 1 and status["behind_s"] >= 0, status
        assert kinds(db) == []  # SQLite has not got it yet
        assert [e.seq for e in read_entries(journal_path(db))] == [entry.seq]
        time.sleep(0.2)
        assert recorder.status()["behind_s"] >= 0.2
    finally:
        lock.release()
    wait_for(lambda: kinds(db) == ["estop"])
    wait_for(lambda: recorder.status()["pending"] == 0)
    assert applied_through(db) == entry.seq
    assert journal_path(db).stat().st_size == 0  # everything written was applied: the file is cut back
    recorder.close()


def test_a_crash_leaves_entries_that_the_next_start_applies_exactly_once(db):
    journal = Journal(journal_path(db))  # as a killed server leaves it: written, never applied
    journal.open(applied_through=0)
    journal.write(
        [
            event("estop"),
            [rec.INSERT_COMMAND, ["c1", 1, "r1", None, 5, "control", "ESTOP", None, 1.0, 2.0, "{}"]],
        ]
    )
    journal.write([event("lease")])
    journal.close()
    recorder = Recorder(db).start()
    assert recorder.replayed == 2
    recorder.close()
    assert kinds(db) == ["estop", "lease"] and applied_through(db) == 2
    with sqlite3.connect(db) as conn:
        assert conn.execute("SELECT name FROM commands WHERE id = 'c1'").fetchall() == [("ESTOP",)]
    again = Recorder(db).start()  # nothing applied twice
    assert again.replayed == 0
    again.close()
    assert kinds(db) == ["estop", "lease"]


def test_entries_sqlite_refuses_are_kept_beside_the_journal_and_counted(db):
    journal = Journal(journal_path(db))
    journal.open(applied_through=0)
    journal.write([event("ghost", session_id=999)])  # no such session: foreign key
    journal.write([["DELETE FROM events", []]])  # not a journal statement: never run
    journal.write([event("kept")])
    journal.close()
    recorder = Recorder(db).start()
    status = recorder.status()
    recorder.close()
    assert kinds(db) == ["kept"] and status["journal_entries_failed"] == 2
    rejected = (journal_path(db).parent / (journal_path(db).name + ".rejected")).read_text().splitlines()
    assert len(rejected) == 2 and "FOREIGN KEY" in rejected[0] and "not a journal statement" in rejected[1]


def test_telemetry_is_bounded_while_the_database_is_locked_and_nothing_queued_is_lost(db):
    recorder = Recorder(db, flush_s=0.01, max_pending=5).start()
    lock = WriteLock(db)
    try:
        for i in range(8):
            recorder.telemetry(rec.INSERT_EVENT, (1, "r1", time.time(), 0.0, f"t{i}", "{}"))
        recorder.journal([event("durable")])  # journal entries are never shed
        status = recorder.status()
    finally:
        lock.release()
    recorder.flush(10)
    recorder.close()
    assert status["telemetry_shed"] == 3 and status["pending_telemetry"] == 5, status
    assert kinds(db) == ["t0", "t1", "t2", "t3", "t4", "durable"]


def test_nothing_is_journaled_after_close(db):
    recorder = Recorder(db).start()
    recorder.close()
    with pytest.raises(RecordClosed):
        recorder.journal([event("late")])


def test_a_durable_write_waits_for_the_lock_instead_of_failing(db):
    recorder = Recorder(db).start()
    lock = WriteLock(db)
    release = threading.Timer(0.5, lock.release)
    release.start()
    try:
        started = time.monotonic()
        assert recorder.durable_future(lambda s: s.db.execute("SELECT 41 + 1").fetchone()[0]).result(10) == 42
        assert time.monotonic() - started >= 0.4  # it waited for the other connection (no error, no loss)
    finally:
        release.join()
        recorder.close()

"""The study record's writer thread: every live write goes through one ordered queue, and none waits for SQLite.

- `journal(items)`: proposals, decisions, commands, events. Appended to the journal
  (server/journal.py: a plain file write, never a SQLite lock), then queued for
  SQLite. `await synced(entry)` waits for the journal's fsync, not for SQLite: so
  an e-stop reaches the robot while another connection holds the write lock, and
  what was sent is on disk (replayed at the next start if SQLite never got it).
- `telemetry(sql, params)`: frames, pose frames, predictions, acks. Queued without
  waiting; committed in batches every `flush_s` (so a kill -9 loses at most that
  much). The queue is bounded (`max_pending`): past it telemetry is dropped and
  counted, journal entries never are.
- `durable(fn)`: everything else that needs a result from SQLite (a new session's
  id, a participant). The caller awaits the commit (synchronous=FULL).

Items are committed in the order they were queued, so foreign keys (a decision's
proposal) always resolve. While SQLite is locked the writer keeps retrying and
nothing queued is lost; `status()` says how far behind it is (`/api/health`).
One connection, one thread; reads use their own connections (`read_store`).
"""

from __future__ import annotations

import asyncio
import logging
import sqlite3
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeVar

from server.journal import Entry, Journal, journal_path
from server.store import Store, open_store

log = logging.getLogger(__name__)
T = TypeVar("T")
MAX_BATCH = 5000
MAX_PENDING_TELEMETRY = 100_000  # ~20 min of one robot's telemetry; past it new telemetry is dropped
BUSY_RETRY_S = 0.05  # the writer's SQLite busy timeout: it retries (and keeps queueing) instead of blocking


@dataclass
class _Telemetry:
    sql: str
    params: Any
    many: bool = False
    at: float = field(default_factory=time.time)


@dataclass
class _Durable:
    fn: Callable[[Store], Any]
    future: Future
    at: float = field(default_factory=time.time)


@dataclass
class _Journaled:
    entry: Entry

    @property
    def at(self) -> float:
        return self.entry.at


COMMIT_ATTEMPTS = 5  # a batch whose COMMIT fails (not a lock: an I/O error) is tried this often


class RecordClosed(RuntimeError):
    """The study record is closed (shutting down): nothing more can be recorded, so nothing may be sent."""


class Recorder:
    def __init__(self, path: str | Path, flush_s: float = 0.25, max_pending: int = MAX_PENDING_TELEMETRY):
        self.path = str(path)
        self.flush_s = flush_s
        self.max_pending = max_pending
        self.journal_file = journal_path(self.path)
        self._journal = Journal(self.journal_file)
        self._cond = threading.Condition()
        self._items: deque = deque()  # queued, not yet taken by the writer
        self._inflight: list = []  # taken by the writer, not yet committed
        self._pending_telemetry = 0
        self._thread: threading.Thread | None = None
        self._next_decision_id = 1
        self.dropped = 0  # telemetry statements that failed (logged)
        self.shed = 0  # telemetry statements not queued because the queue was full
        self.failed_entries = 0  # journal entries SQLite refused (kept in <journal>.rejected)
        self.committed_batches = 0
        self.replayed = 0  # journal entries applied at start-up
        self._closed = False
        self._stopping = False
        self._stop_by = float("inf")
        self._urgent = 0  # queued items that are not telemetry (commit them now)

    def start(self) -> Recorder:
        store = open_store(self.path, durable=True)
        store.conn.isolation_level = None  # explicit BEGIN/COMMIT/SAVEPOINT below
        applied = store.db.execute("SELECT applied_through FROM journal_state WHERE id = 1").fetchone()[0]
        pending = self._journal.open(applied)
        if pending:  # a crash left entries SQLite never got: apply them before anything new
            self._commit(store, [_Journaled(e) for e in pending])
            self.replayed = len(pending)
            log.warning("study record: %d journal entries replayed from %s", len(pending), self.journal_file)
        store.conn.execute(f"PRAGMA busy_timeout={int(BUSY_RETRY_S * 1000)}")
        last = store.db.execute("SELECT coalesce(max(id), 0) FROM decisions").fetchone()[0]
        self._next_decision_id = last + 1
        self._thread = threading.Thread(
            target=self._run, args=(store,), name="study-record-writer", daemon=True
        )
        self._thread.start()
        return self

    # ------------------------------------------------------------ producers (any thread)

    def _put(self, item) -> None:
        with self._cond:
            self._items.append(item)
            self._urgent += 1
            self._cond.notify()

    def telemetry(self, sql: str, params: Iterable[Any] = ()) -> None:
        self._put_telemetry(_Telemetry(sql, tuple(params)))

    def telemetry_many(self, sql: str, rows: list[tuple]) -> None:
        if rows:
            self._put_telemetry(_Telemetry(sql, rows, many=True))

    def _put_telemetry(self, item: _Telemetry) -> None:
        with self._cond:
            if self._closed:
                return
            if self._pending_telemetry >= self.max_pending:
                self.shed += 1
                return
            self._pending_telemetry += 1
            self._items.append(item)
            self._cond.notify()

    def new_decision_id(self) -> int:
        """Decision ids are given out here, so a decision has its id before SQLite has its row."""
        with self._cond:
            decision_id, self._next_decision_id = self._next_decision_id, self._next_decision_id + 1
        return decision_id

    def journal(self, items: list[list]) -> Entry | None:
        """Append `items` ([sql, params] from server.live_record) to the journal and queue them for SQLite."""
        if not items:
            return None
        with self._cond:  # one lock: journal order is queue order
            if self._closed:
                raise RecordClosed("the study record is closed")
            entry = self._journal.write(items)
            self._items.append(_Journaled(entry))
            self._urgent += 1
            self._cond.notify()
        return entry

    async def synced(self, entry: Entry | None) -> None:
        """Wait until `entry` is fsynced (in the journal, or committed to SQLite): it survives a power cut."""
        if entry is not None:
            await asyncio.wrap_future(self._journal.synced(entry.seq))

    def durable_future(self, fn: Callable[[Store], T]) -> Future:
        future: Future = Future()
        if self._closed:
            future.set_exception(RuntimeError("the study record is closed"))
        else:
            self._put(_Durable(fn, future))
        return future

    async def durable(self, fn: Callable[[Store], T]) -> T:
        """Run `fn(store)` in its own savepoint, commit with fsync, return its result."""
        return await asyncio.wrap_future(self.durable_future(fn))

    def flush(self, timeout: float = 5.0) -> None:
        """Block until everything queued so far is committed (tests, shutdown)."""
        self.durable_future(lambda store: None).result(timeout)

    def status(self) -> dict:
        """How far the study record is behind the live loop (for /api/health and the console)."""
        now = time.time()
        with self._cond:
            waiting = list(self._inflight[:1]) + list(self._items)[:1]
            items = len(self._items) + len(self._inflight)
            journal = sum(isinstance(i, _Journaled) for i in self._inflight) + sum(
                isinstance(i, _Journaled) for i in self._items
            )
            telemetry = self._pending_telemetry
        oldest = min((i.at for i in waiting), default=None)
        return {
            "behind_s": round(now - oldest, 3) if oldest is not None else 0.0,
            "pending": items,
            "pending_journal_entries": journal,
            "pending_telemetry": telemetry,
            "telemetry_shed": self.shed,
            "telemetry_failed": self.dropped,
            "journal_entries_failed": self.failed_entries,
        }

    def close(self, timeout: float = 5.0) -> None:
        if self._thread is None or self._closed:
            return
        with self._cond:
            self._closed = self._stopping = True
            self._stop_by = time.monotonic() + timeout
            self._cond.notify()
        self._thread.join(timeout)
        self._journal.close()

    # ------------------------------------------------------------ the writer thread

    def _run(self, store: Store) -> None:
        deadline = time.monotonic() + self.flush_s
        while True:
            with self._cond:
                while not self._stopping and not self._due(deadline):
                    self._cond.wait(max(0.0, deadline - time.monotonic()) if self._items else None)
                take = min(len(self._items), MAX_BATCH)
                self._inflight = [self._items.popleft() for _ in range(take)]
                self._urgent = sum(not isinstance(i, _Telemetry) for i in self._items) if self._items else 0
                stopping = self._stopping and not self._items
            for attempt in range(COMMIT_ATTEMPTS):
                if not self._inflight or self._commit(
                    store, self._inflight, last=attempt == COMMIT_ATTEMPTS - 1
                ):
                    break
                time.sleep(0.2 * (attempt + 1))
            with self._cond:
                self._pending_telemetry -= sum(isinstance(i, _Telemetry) for i in self._inflight)
                self._inflight = []
            deadline = time.monotonic() + self.flush_s
            if stopping:
                break
        store.close()

    def _due(self, deadline: float) -> bool:  # holding the lock
        if not self._items:
            return False
        return self._urgent > 0 or len(self._items) >= MAX_BATCH or time.monotonic() >= deadline

    def _begin(self, conn: sqlite3.Connection) -> bool:
        """BEGIN IMMEDIATE, retried while SQLite is locked; False only if closing gave up waiting."""
        noted = 0.0
        while True:
            try:
                conn.execute("BEGIN IMMEDIATE")
                return True
            except sqlite3.OperationalError as exc:
                if self._stopping and time.monotonic() > self._stop_by:
                    log.error("study record: still locked at shutdown (%s); the journal keeps the rest", exc)
                    return False
                if time.monotonic() - noted > 10:
                    noted = time.monotonic()
                    log.warning(
                        "study record: waiting for the database (%s); the journal has every record", exc
                    )
                time.sleep(BUSY_RETRY_S / 2)

    def _commit(self, store: Store, items: list, last: bool = True) -> bool:
        """One transaction for `items`, retried while SQLite is locked (nothing is dropped for a lock).

        False if the COMMIT failed and `last` is False (the caller tries the batch again)."""
        from server.live_record import apply_item

        conn = store.conn
        if not self._begin(conn):
            for item in items:
                if isinstance(item, _Durable):
                    item.future.set_exception(
                        RuntimeError("the study record closed while the database was locked")
                    )
            return True

        results: list[tuple[Future, bool, Any]] = []
        applied_through = None
        try:
            for item in items:
                if isinstance(item, _Telemetry):
                    try:
                        (conn.executemany if item.many else conn.execute)(item.sql, item.params)
                    except sqlite3.Error as exc:
                        self.dropped += 1
                        log.error("study record: telemetry write failed (%s): %s", exc, item.sql[:80])
                    continue
                conn.execute("SAVEPOINT item")
                try:
                    if isinstance(item, _Journaled):
                        for part in item.entry.items:
                            apply_item(store, part)
                        applied_through = item.entry.seq
                        value = None
                    else:
                        value = item.fn(store)
                    conn.execute("RELEASE item")
                    if isinstance(item, _Durable):
                        results.append((item.future, True, value))
                except Exception as exc:  # the caller gets the error; the batch goes on
                    conn.execute("ROLLBACK TO item")
                    conn.execute("RELEASE item")
                    if isinstance(item, _Durable):
                        results.append((item.future, False, exc))
                    else:
                        applied_through = item.entry.seq
                        self._reject(item.entry, exc)
            if applied_through is not None:
                conn.execute("UPDATE journal_state SET applied_through = ? WHERE id = 1", [applied_through])
            conn.execute("COMMIT")
            self.committed_batches += 1
        except sqlite3.Error as exc:
            log.exception("study record: commit failed%s", "" if last else "; trying again")
            try:
                conn.execute("ROLLBACK")
            except sqlite3.Error:
                pass
            if not last:
                return False
            results = [(i.future, False, exc) for i in items if isinstance(i, _Durable)]
            applied_through = None  # the journal keeps them: replayed at the next start
        if applied_through is not None:
            self._journal.applied(applied_through)
        for future, ok, value in results:
            if ok:
                future.set_result(value)
            else:
                future.set_exception(value)
        return True

    def _reject(self, entry: Entry, exc: Exception) -> None:
        """SQLite refused a journal entry (say, a foreign key): keep it beside the journal, never silently."""
        import json

        self.failed_entries += 1
        log.error(
            "study record: journal entry %d refused (%s); kept in %s.rejected",
            entry.seq,
            exc,
            self.journal_file,
        )
        with open(f"{self.journal_file}.rejected", "a") as f:
            f.write(
                json.dumps({"seq": entry.seq, "at": entry.at, "items": entry.items, "error": str(exc)}) + "\n"
            )


def read_store(path: str | Path) -> Store:
    """A connection for reads (routes, export); WAL lets it read while the writer writes."""
    return open_store(path, migrate=False)

"""The study record's writer thread: every live write goes through one ordered queue.

- `telemetry(sql, params)`: frames, pose frames, predictions, proposals, acks.
  Queued without waiting; committed in batches every `flush_s` (so a kill -9
  loses at most that much).
- `durable(fn)`: decisions, commands, e-stops. The caller awaits the commit
  (synchronous=FULL, i.e. fsynced) before acting, so nothing is sent that the
  record does not hold. A durable item also commits all telemetry queued before
  it, in order, so foreign keys (a decision's proposal) always resolve.

One connection, one thread: no lock contention, no writes on the event loop.
Reads use their own connections (`read_store`).
"""

from __future__ import annotations

import asyncio
import logging
import queue
import sqlite3
import threading
import time
from collections.abc import Callable, Iterable
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TypeVar

from server.store import Store, open_store

log = logging.getLogger(__name__)
T = TypeVar("T")
MAX_BATCH = 5000


@dataclass
class _Telemetry:
    sql: str
    params: Any
    many: bool = False


@dataclass
class _Durable:
    fn: Callable[[Store], Any]
    future: Future


_STOP = object()


class Recorder:
    def __init__(self, path: str | Path, flush_s: float = 0.25):
        self.path = str(path)
        self.flush_s = flush_s
        self._queue: queue.SimpleQueue = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self.dropped = 0  # telemetry statements that failed (logged)
        self.committed_batches = 0
        self._closed = False

    def start(self) -> Recorder:
        store = open_store(self.path, durable=True)
        store.conn.isolation_level = None  # explicit BEGIN/COMMIT/SAVEPOINT below
        self._thread = threading.Thread(
            target=self._run, args=(store,), name="study-record-writer", daemon=True
        )
        self._thread.start()
        return self

    # ------------------------------------------------------------ producers (any thread)

    def telemetry(self, sql: str, params: Iterable[Any] = ()) -> None:
        if not self._closed:
            self._queue.put(_Telemetry(sql, tuple(params)))

    def telemetry_many(self, sql: str, rows: list[tuple]) -> None:
        if rows and not self._closed:
            self._queue.put(_Telemetry(sql, rows, many=True))

    def durable_future(self, fn: Callable[[Store], T]) -> Future:
        future: Future = Future()
        if self._closed:
            future.set_exception(RuntimeError("the study record is closed"))
        else:
            self._queue.put(_Durable(fn, future))
        return future

    async def durable(self, fn: Callable[[Store], T]) -> T:
        """Run `fn(store)` in its own savepoint, commit with fsync, return its result."""
        return await asyncio.wrap_future(self.durable_future(fn))

    def flush(self, timeout: float = 5.0) -> None:
        """Block until everything queued so far is committed (tests, shutdown)."""
        self.durable_future(lambda store: None).result(timeout)

    def close(self, timeout: float = 5.0) -> None:
        if self._thread is None or self._closed:
            return
        self._queue.put(_STOP)
        self._closed = True
        self._thread.join(timeout)

    # ------------------------------------------------------------ the writer thread

    def _run(self, store: Store) -> None:
        telemetry: list[_Telemetry] = []
        durables: list[_Durable] = []
        deadline = time.monotonic() + self.flush_s
        stopping = False
        while not stopping:
            timeout = max(0.0, deadline - time.monotonic()) if telemetry else None
            try:
                item = self._queue.get(timeout=timeout)
            except queue.Empty:
                item = None
            while item is not None:
                if item is _STOP:
                    stopping = True
                elif isinstance(item, _Durable):
                    durables.append(item)
                else:
                    telemetry.append(item)
                if len(telemetry) >= MAX_BATCH:
                    break
                try:
                    item = self._queue.get_nowait()
                except queue.Empty:
                    item = None
            due = time.monotonic() >= deadline
            if durables or stopping or len(telemetry) >= MAX_BATCH or (telemetry and due):
                self._commit(store, telemetry, durables)
                telemetry, durables = [], []
                deadline = time.monotonic() + self.flush_s
        store.close()

    def _commit(self, store: Store, telemetry: list[_Telemetry], durables: list[_Durable]) -> None:
        conn = store.conn
        results: list[tuple[Future, bool, Any]] = []
        try:
            conn.execute("BEGIN IMMEDIATE")
            for item in telemetry:
                try:
                    (conn.executemany if item.many else conn.execute)(item.sql, item.params)
                except sqlite3.Error as exc:
                    self.dropped += 1
                    log.error("study record: telemetry write failed (%s): %s", exc, item.sql[:80])
            for item in durables:
                conn.execute("SAVEPOINT durable")
                try:
                    value = item.fn(store)
                    conn.execute("RELEASE durable")
                    results.append((item.future, True, value))
                except Exception as exc:  # the caller gets the error; the batch goes on
                    conn.execute("ROLLBACK TO durable")
                    conn.execute("RELEASE durable")
                    results.append((item.future, False, exc))
            conn.execute("COMMIT")
            self.committed_batches += 1
        except sqlite3.Error as exc:
            log.exception("study record: commit failed")
            try:
                conn.execute("ROLLBACK")
            except sqlite3.Error:
                pass
            results = [(item.future, False, exc) for item in durables]
        for future, ok, value in results:
            if ok:
                future.set_result(value)
            else:
                future.set_exception(value)


def read_store(path: str | Path) -> Store:
    """A connection for reads (routes, export); WAL lets it read while the writer writes."""
    return open_store(path, migrate=False)

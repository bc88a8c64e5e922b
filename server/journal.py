"""The study record's journal: an append-only file beside the database that every durable record reaches first.

SQLite can stay locked for seconds (a second connection in `BEGIN IMMEDIATE`, an
`import` into the live database), and the live loop must never wait for it. So a
durable record (proposal, decision, command, event) is one JSON line appended here:
`write()` is a plain `os.write` from the caller (no lock shared with SQLite; the
line is in the kernel's page cache, so a `kill -9` right after cannot lose it),
and the journal's own thread fsyncs it (`synced(seq)` waits for that). The
recorder's writer thread applies each entry to SQLite when it can and marks it
applied (`journal_state.applied_through`, same transaction); at start-up every
entry past that mark is applied again, so replay is idempotent. Once everything
written has been applied the file is cut back to empty.

Entry: `{"seq": N, "at": <unix time>, "items": [[kind, payload], ...]}` - the items
of one entry are applied together (one savepoint). A torn last line (a crash in
the middle of a write) is skipped with a warning: it was never acknowledged.
"""

from __future__ import annotations

import json
import logging
import os
import threading
import time
from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Entry:
    seq: int
    at: float
    items: list


def journal_path(database: str | Path) -> Path:
    """`<database>.record-journal` (not `-journal`: that name is SQLite's own rollback journal).

    An in-memory database (tests) gets a journal in a fresh temporary folder."""
    if str(database) == ":memory:":
        import tempfile

        return Path(tempfile.mkdtemp(prefix="handover-journal-")) / "memory.record-journal"
    return Path(f"{database}.record-journal")


def read_entries(path: Path) -> list[Entry]:
    """Every whole entry in the file, in order."""
    if not path.exists():
        return []
    entries = []
    with path.open("rb") as f:
        for number, line in enumerate(f, 1):
            try:
                raw = json.loads(line)
                entries.append(Entry(int(raw["seq"]), float(raw["at"]), list(raw["items"])))
            except (ValueError, KeyError, TypeError):
                log.warning("%s line %d is not a whole journal entry (torn write?): skipped", path, number)
    return entries


class Journal:
    def __init__(self, path: str | Path):
        self.path = Path(path)
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._fd: int | None = None
        self._next_seq = 1
        self._written = 0  # highest seq written
        self._synced = 0  # highest seq fsynced (or applied to SQLite, which fsyncs too)
        self._waiters: list[tuple[int, Future]] = []
        self._closed = False
        self._thread: threading.Thread | None = None

    def open(self, applied_through: int) -> list[Entry]:
        """Open for appending; returns the entries not yet applied (seq > `applied_through`), to replay."""
        entries = read_entries(self.path)
        last = max([applied_through, *(e.seq for e in entries)])
        self._next_seq = last + 1
        self._written = self._synced = last
        self._fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
        self._thread = threading.Thread(target=self._fsync_forever, name="study-record-journal", daemon=True)
        self._thread.start()
        return [e for e in entries if e.seq > applied_through]

    def write(self, items: list) -> Entry:
        """Append one entry (never blocks on SQLite); durable against a process kill at once, fsynced soon."""
        with self._lock:
            if self._fd is None or self._closed:
                raise RuntimeError("the study record's journal is closed")
            entry = Entry(self._next_seq, time.time(), items)
            line = json.dumps({"seq": entry.seq, "at": entry.at, "items": items}, separators=(",", ":"))
            os.write(self._fd, line.encode() + b"\n")
            self._next_seq += 1
            self._written = entry.seq
            self._wake.notify()
        return entry

    def synced(self, seq: int) -> Future:
        """A future that resolves once entry `seq` is fsynced."""
        future: Future = Future()
        with self._lock:
            if seq <= self._synced:
                future.set_result(None)
            else:
                self._waiters.append((seq, future))
        return future

    def applied(self, seq: int) -> None:
        """The writer committed every entry up to `seq`: once nothing newer is written, empty the file."""
        with self._lock:
            if self._fd is None:
                return
            if seq >= self._written:
                os.ftruncate(self._fd, 0)
                self._mark_synced(seq)  # SQLite committed them with synchronous=FULL

    def close(self) -> None:
        with self._lock:
            self._closed = True
            self._wake.notify()
        if self._thread is not None:
            self._thread.join(5)
        with self._lock:
            if self._fd is not None:
                os.fsync(self._fd)
                os.close(self._fd)
                self._fd = None
            self._mark_synced(self._written)

    def _mark_synced(self, seq: int) -> None:  # holding the lock
        self._synced = max(self._synced, seq)
        ready = [f for s, f in self._waiters if s <= self._synced]
        self._waiters = [(s, f) for s, f in self._waiters if s > self._synced]
        for future in ready:
            future.set_result(None)

    def _fsync_forever(self) -> None:
        while True:
            with self._lock:
                while self._written <= self._synced and not self._closed:
                    self._wake.wait()
                if self._closed:
                    return
                target, fd = self._written, self._fd
            try:
                os.fsync(fd)  # outside the lock: writers go on appending meanwhile (group commit)
            except OSError:
                log.exception("fsync of %s failed", self.path)
                time.sleep(0.1)
                continue
            with self._lock:
                self._mark_synced(target)

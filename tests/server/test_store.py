"""The study database: migrations, WAL, and FACT sessions in and out unchanged."""

from __future__ import annotations

import sqlite3
import subprocess
import sys

import numpy as np
import pytest

from migrations import MIGRATIONS, SCHEMA_VERSION, migration_names
from policy.fact_csv import FactFormatError, fact_csv_bytes, write_fact_csv
from server.fact_io import export_fact_file, import_fact_file, iter_fact_chunks, load_fact_session
from server.store import STUDY_TABLES, StoreError, open_store
from tests.conftest import make_fact_session


@pytest.fixture
def store(tmp_path):
    s = open_store(tmp_path / "study.db")
    yield s
    s.close()


def test_first_open_creates_the_whole_study_record(store):
    tables = set(store.db.table_names())
    assert set(STUDY_TABLES) <= tables
    assert store.schema_version() == SCHEMA_VERSION == len(migration_names())
    assert store.db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"


def test_migrations_applied_twice_are_a_no_op(tmp_path):
    path = tmp_path / "twice.db"
    open_store(path).close()
    again = open_store(path)
    MIGRATIONS.apply(again.db)
    assert [m.name for m in MIGRATIONS.applied(again.db)] == migration_names()  # each once, in order
    assert again.counts() == {t: 0 for t in STUDY_TABLES}


def test_numbers_are_stored_as_float64(store, tmp_path):
    path = tmp_path / "p2_2022-07-26.csv"
    session = make_fact_session("p2_2022-07-26")
    session.numeric[0, 3] = 0.1 + 0.2  # needs all 17 digits
    write_fact_csv(session, path)
    sid = import_fact_file(store, path)
    assert (
        store.db.execute("SELECT base_x FROM frames WHERE session_id=? AND step=0", [sid]).fetchone()[0]
        == 0.1 + 0.2
    )


def test_import_then_export_reproduces_the_file(store, tmp_path):
    source = tmp_path / "p1_2022-07-25.csv"
    session = make_fact_session(rows=600, episodes=4)
    data = bytearray(fact_csv_bytes(session))
    source.write_bytes(bytes(data).replace(b",0.0,", b",0,", 20))  # odd cells survive too
    sid = import_fact_file(store, source)
    out = export_fact_file(store, sid, tmp_path / "out.csv")
    assert out.read_bytes() == source.read_bytes()
    assert store.db.execute("SELECT code FROM participants").fetchone()[0] == "p1"
    assert store.db.execute("SELECT count(*) FROM episodes WHERE session_id=?", [sid]).fetchone()[0] == 4
    clean = export_fact_file(store, sid, tmp_path / "clean.csv", header="clean")
    assert clean.read_bytes().split(b"\r\n", 1)[1] == source.read_bytes().split(b"\r\n", 1)[1]


def test_export_reads_frames_in_chunks_and_keeps_every_value(store, tmp_path):
    source = tmp_path / "p6_2022-08-02.csv"
    data = fact_csv_bytes(make_fact_session(rows=1000, episodes=4, seed=5))
    source.write_bytes(data.replace(b",0.0,", b",0,", 30))
    sid = import_fact_file(store, source)
    chunks = list(iter_fact_chunks(store, sid, chunk_rows=300))
    assert [len(c) for c in chunks] == [300, 300, 300, 100]
    whole = load_fact_session(store, sid)
    assert sum(len(c.verbatim) for c in chunks) == len(whole.verbatim) > 0
    assert np.array_equal(np.concatenate([c.numeric for c in chunks]), whole.numeric)
    out = export_fact_file(store, sid, tmp_path / "out.csv")
    assert out.read_bytes() == source.read_bytes()


def test_exporting_a_session_without_frames_creates_no_file(store, tmp_path):
    sid = store.db.execute("INSERT INTO sessions (condition, started_at) VALUES ('teleop', 0)").lastrowid
    with pytest.raises(StoreError, match=f"session {sid} has no frames"):
        export_fact_file(store, sid, tmp_path / "none.csv")
    assert not (tmp_path / "none.csv").exists()


def test_a_bad_file_imports_nothing(store, tmp_path):
    good = make_fact_session(rows=200)
    bad_path = tmp_path / "p9_bad.csv"
    bad_path.write_bytes(fact_csv_bytes(good).replace(b"TO PARTICIPANT", b"TO MARS"))
    with pytest.raises(FactFormatError, match="unknown status value 'TO MARS'"):
        import_fact_file(store, bad_path)
    assert store.counts() == {t: 0 for t in STUDY_TABLES}


def test_a_failure_mid_import_rolls_back(store, tmp_path, monkeypatch):
    path = tmp_path / "p3_x.csv"
    write_fact_csv(make_fact_session(rows=200), path)
    import server.fact_io as fact_io

    def boom(*_args, **_kwargs):
        raise sqlite3.OperationalError("disk full")

    monkeypatch.setattr(fact_io, "insert_episode_summaries", boom)
    with pytest.raises(sqlite3.OperationalError):
        import_fact_file(store, path)
    assert store.counts() == {t: 0 for t in STUDY_TABLES}


def test_unknown_session_is_a_clear_error(store):
    with pytest.raises(StoreError, match="no session with id 42"):
        load_fact_session(store, 42)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "server.cli", *args], capture_output=True, text=True, timeout=120
    )


def test_command_line_import_export_and_info(tmp_path):
    db = str(tmp_path / "cli.db")
    good = tmp_path / "p4_2022-08-01.csv"
    write_fact_csv(make_fact_session(rows=150), good)
    bad = tmp_path / "p5_bad.csv"
    bad.write_text("episode,time (s)\n0,0.0\n")
    result = _cli("import", str(good), str(bad), "--db", db)
    assert result.returncode != 0
    assert "imported" in result.stdout and "session 1 (150 rows)" in result.stdout
    assert f"not imported: {bad}" in result.stdout
    assert "1 of 2 files not imported" in result.stderr
    out = tmp_path / "back.csv"
    assert _cli("export", "1", "--out", str(out), "--db", db).returncode == 0
    assert out.read_bytes() == good.read_bytes()
    missing = _cli("export", "7", "--out", str(out), "--db", db)
    assert missing.returncode != 0 and "no session with id 7" in missing.stderr
    info = _cli("db", "info", "--db", db)
    assert (
        f"schema version: {SCHEMA_VERSION}" in info.stdout
        and "frames" in info.stdout
        and "150" in info.stdout
    )

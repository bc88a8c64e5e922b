"""Migration 008 (CHECK constraints on the fixed vocabularies) on a study record made by release 85fc9cb.

tests/fixtures/release_85fc9cb.sql is that release's own database, dumped as text by
tests/fixtures/make_release_db.py: live sessions with every decision action it writes, an episode and
observer labels, and an imported FACT session.
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

import httpx
import pytest

from migrations import m008_enum_checks, migration_names
from policy.fact_schema import HandoverType, Otp
from policy.vocabulary import Control, DecisionAction, Primitive
from server.api_models import Mode, ProposalStatus
from server.store import StoreError, open_store
from tests.server.api_rig import InProcessServer

DUMP = Path(__file__).resolve().parents[1] / "fixtures" / "release_85fc9cb.sql"
REBUILT = ("proposals", "decisions", "episodes")


def release_db(path: Path) -> Path:
    conn = sqlite3.connect(path)
    conn.executescript(DUMP.read_text())
    conn.close()
    return path


def contents(path: Path) -> dict:
    """Every table's rows, every index and the applied migrations, read through a plain connection."""
    conn = sqlite3.connect(path)
    try:
        tables = [
            r[0] for r in conn.execute("SELECT name FROM sqlite_master WHERE type = 'table' ORDER BY name")
        ]
        return {
            "rows": {t: conn.execute(f"SELECT * FROM [{t}] ORDER BY rowid").fetchall() for t in tables},
            "indexes": sorted(conn.execute("SELECT name, tbl_name FROM sqlite_master WHERE type = 'index'")),
            "migrations": [r[0] for r in conn.execute("SELECT name FROM _sqlite_migrations ORDER BY rowid")],
        }
    finally:
        conn.close()


def test_the_release_database_is_migrated_in_place_and_keeps_every_row(tmp_path):
    path = release_db(tmp_path / "study.db")
    before = contents(path)
    assert "008_enum_checks" not in before["migrations"] and len(before["migrations"]) == 5
    actions = {r[6] for r in before["rows"]["decisions"]}
    assert actions == {a.value for a in DecisionAction} - {"auto_skipped"}  # the release wrote all the others

    store = open_store(path)
    try:
        assert store.schema_version() == len(migration_names())
        assert store.db.execute("PRAGMA foreign_key_check").fetchall() == []
        assert store.integrity_ok()
    finally:
        store.close()
    after = contents(path)
    assert after["migrations"] == [*before["migrations"], "008_enum_checks"]
    for table, rows in before["rows"].items():
        if table != "_sqlite_migrations":
            assert after["rows"][table] == rows, table  # same rows, same ids, same order, same columns
    assert after["indexes"] == before["indexes"]
    assert len(after["rows"]["decisions"]) == 13 and len(after["rows"]["episodes"]) == 3
    decision_2 = after["rows"]["decisions"][1]
    assert (decision_2[5], decision_2[6], decision_2[-2]) == (
        "server",
        "expire",
        "assist",
    )  # actor, action, mode


@pytest.mark.parametrize(
    ("sql", "column"),
    [
        (
            "INSERT INTO decisions (session_id, created_at, time_s, actor, action) VALUES (1, 0, 0, 'op', 'expired')",
            "action",
        ),
        (
            "INSERT INTO decisions (session_id, created_at, time_s, actor, action, executed_primitive)"
            " VALUES (1, 0, 0, 'op', 'manual', 'DANCE')",
            "executed_primitive",
        ),
        ("UPDATE proposals SET status = 'done' WHERE rowid = 1", "status"),
        ("UPDATE proposals SET mode = 'autonomous' WHERE rowid = 1", "mode"),
        ("UPDATE episodes SET mode = 'manual' WHERE id = 1", "mode"),
        ("UPDATE episodes SET otp = 'CENTRE' WHERE id = 1", "otp"),
    ],
)
def test_the_checks_hold_after_the_migration(tmp_path, sql, column):
    store = open_store(release_db(tmp_path / "study.db"))
    try:
        with pytest.raises(sqlite3.IntegrityError, match=f"CHECK constraint failed: {column} IN"):
            store.db.execute(sql)
        store.db.execute(
            "UPDATE decisions SET action = 'auto_skipped' WHERE id = 1"
        )  # every member is allowed
    finally:
        store.close()


def test_running_it_again_after_a_crash_before_its_record_changes_nothing(tmp_path):
    path = release_db(tmp_path / "study.db")
    store = open_store(path)
    try:
        assert store.db.execute("PRAGMA foreign_keys").fetchone()[0] == 1  # turned back on after the rebuild
        migrated = contents(path)
        m008_enum_checks.enum_checks(store.db)  # as if the process died between its commit and its record
        assert store.db.execute("PRAGMA foreign_keys").fetchone()[0] == 1
    finally:
        store.close()
    assert contents(path) == migrated


def test_the_app_serves_the_migrated_release_database(tmp_path):
    server = InProcessServer(tmp_path, database=release_db(tmp_path / "study.db"))
    try:
        sessions = httpx.get(f"{server.base}/api/sessions", headers=server.headers("viewer")).json()
        assert [s["condition"] for s in sessions].count("imported") == 1 and len(sessions) >= 7
        decisions = httpx.get(
            f"{server.base}/api/sessions/1/decisions", headers=server.headers("viewer")
        ).json()
        assert [d["action"] for d in decisions] == ["reject", "expire", "change_otp"]
        assert decisions[2]["executed_otp"] == "LEFT" and decisions[2]["mode"] == "assist"
    finally:
        server.stop()


def test_a_value_outside_the_vocabulary_is_refused_naming_the_rows_and_nothing_changes(tmp_path):
    path = release_db(tmp_path / "study.db")
    conn = sqlite3.connect(path)
    conn.execute("UPDATE decisions SET action = 'expired' WHERE id IN (2, 13)")  # decision_log.py's old word
    conn.execute("UPDATE episodes SET mode = 'wizard' WHERE id = 2")
    conn.commit()
    conn.close()
    before = contents(path)

    with pytest.raises(StoreError) as refused:
        open_store(path)
    message = str(refused.value)
    assert "\n" not in message and "nothing was changed" in message
    assert "decisions.action id 2 ('expired'), id 13 ('expired')" in message
    assert "episodes.mode id 2 ('wizard')" in message
    assert contents(path) == before  # every row as it was, and 008 not recorded
    conn = sqlite3.connect(path)
    assert "CHECK" not in conn.execute("SELECT sql FROM sqlite_master WHERE name = 'decisions'").fetchone()[0]
    conn.close()


def test_the_migration_keeps_its_own_copy_of_each_vocabulary_and_it_matches_this_release():
    assert m008_enum_checks.DECISION_ACTIONS == tuple(a.value for a in DecisionAction)
    assert m008_enum_checks.PRIMITIVES == tuple(p.value for p in Primitive)
    assert m008_enum_checks.CONTROLS == tuple(c.value for c in Control)
    assert m008_enum_checks.OTPS == tuple(Otp.texts())
    assert m008_enum_checks.MODES == tuple(m.value for m in Mode)
    assert m008_enum_checks.PROPOSAL_STATUSES == tuple(s.value for s in ProposalStatus)
    assert m008_enum_checks.HANDOVER_TYPES == tuple(HandoverType.texts())

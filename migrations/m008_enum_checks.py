"""008: CHECK constraints on the columns that hold a fixed vocabulary (released once merged; never edit).

- `decisions.action`: `policy.vocabulary.DecisionAction`; `decisions.proposed_primitive` a primitive,
  `decisions.executed_primitive` a primitive or a control, `proposed_otp` / `executed_otp` an OTP.
- `proposals.status` (`ProposalStatus`), `proposals.mode` (`Mode`), `proposals.primitive`, `proposals.otp`.
- `episodes.mode` (`Mode`), `episodes.handover_type` (FACT `HandoverType`), `episodes.otp` (FACT `Otp`).
  (`annotations.quality` / `handover_type` and `sessions.condition` have had theirs since 001.)

SQLite cannot add a CHECK to a table, so each table is rebuilt (SQLite's documented procedure, in one
transaction with foreign keys off): created again with the CHECKs under a new name, every row copied
with its id, the old one dropped, the new one renamed and its index made again. A database
holding a value outside a vocabulary is refused before anything changes: `EnumViolation` names the
table, column, row ids and values, and the migration's transaction leaves the file as it was.

The values are written out here, not imported: a released migration must keep meaning what it meant
(tests/server/test_migration_checks.py checks they match the enums of this release).
"""

from __future__ import annotations

import sqlite3

from sqlite_utils import Database

from migrations import MIGRATIONS

DECISION_ACTIONS = (
    "approve",
    "change_otp",
    "reject",
    "veto",
    "expire",
    "manual",
    "hold",
    "resume",
    "reverse",
    "estop",
    "reset",
    "auto_execute",
    "auto_skipped",
)
PRIMITIVES = ("APPROACH", "REACH", "RETRACT", "STORAGE_EXCHANGE")
CONTROLS = ("HOLD", "RESUME", "REVERSE", "ESTOP", "RESET")
OTPS = ("LEFT", "MIDDLE", "RIGHT")
MODES = ("teleop", "assist", "auto")
PROPOSAL_STATUSES = ("pending", "approved", "rejected", "vetoed", "expired", "superseded", "executed")
HANDOVER_TYPES = ("ROBOT TO HUMAN", "HUMAN TO ROBOT", "BOTH")

# table -> column -> allowed values (NULL stays allowed where the column allowed it)
CHECKS: dict[str, dict[str, tuple[str, ...]]] = {
    "proposals": {"primitive": PRIMITIVES, "otp": OTPS, "mode": MODES, "status": PROPOSAL_STATUSES},
    "decisions": {
        "action": DECISION_ACTIONS,
        "proposed_primitive": PRIMITIVES,
        "proposed_otp": OTPS,
        "executed_primitive": PRIMITIVES + CONTROLS,
        "executed_otp": OTPS,
    },
    "episodes": {"handover_type": HANDOVER_TYPES, "otp": OTPS, "mode": MODES},
}


def _check(column: str, values: tuple[str, ...]) -> str:
    return f"CHECK ({column} IN ({', '.join(repr(v) for v in values)}))"


_c = {
    table: {column: _check(column, values) for column, values in cols.items()}
    for table, cols in CHECKS.items()
}

# The tables as 001 and 003 made them, with the CHECKs (columns in the same order, so `SELECT *` is unchanged).
TABLES = {
    "proposals": f"""CREATE TABLE proposals (
    id TEXT PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    prediction_id INTEGER REFERENCES predictions(id),
    created_at REAL NOT NULL,
    time_s REAL NOT NULL,
    decision_point TEXT NOT NULL,
    primitive TEXT NOT NULL {_c["proposals"]["primitive"]},
    otp TEXT {_c["proposals"]["otp"]},
    confidence REAL,
    probabilities TEXT NOT NULL DEFAULT '{{}}',  -- JSON {{classifier: [p...]}}
    model_version TEXT,
    mode TEXT NOT NULL {_c["proposals"]["mode"]},
    expires_at REAL,
    status TEXT NOT NULL DEFAULT 'pending' {_c["proposals"]["status"]},
    resolved_at REAL
)""",
    "decisions": f"""CREATE TABLE decisions (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    proposal_id TEXT REFERENCES proposals(id),
    created_at REAL NOT NULL,
    time_s REAL NOT NULL,
    actor TEXT NOT NULL,                -- operator client id, 'policy' (auto mode) or 'server' (expiry)
    action TEXT NOT NULL {_c["decisions"]["action"]},
    proposed_primitive TEXT {_c["decisions"]["proposed_primitive"]},
    proposed_otp TEXT {_c["decisions"]["proposed_otp"]},
    executed_primitive TEXT {_c["decisions"]["executed_primitive"]},
    executed_otp TEXT {_c["decisions"]["executed_otp"]},
    reaction_time_s REAL,               -- proposal shown -> operator acted
    details TEXT NOT NULL DEFAULT '{{}}',
    mode TEXT GENERATED ALWAYS AS (json_extract(details, '$.mode')) VIRTUAL,
    person TEXT GENERATED ALWAYS AS (json_extract(details, '$.person')) VIRTUAL
)""",
    "episodes": f"""CREATE TABLE episodes (
    id INTEGER PRIMARY KEY,
    session_id INTEGER NOT NULL REFERENCES sessions(id),
    number INTEGER NOT NULL,            -- FACT `episode`, counted from 0
    start_time_s REAL NOT NULL,
    end_time_s REAL,
    handover_type TEXT {_c["episodes"]["handover_type"]},
    otp TEXT {_c["episodes"]["otp"]},
    length_s REAL,
    pause_work_s REAL,                  -- time held at the participant's desk
    pause_storage_s REAL,               -- time at the storage desk
    mode TEXT {_c["episodes"]["mode"]},  -- the mode in force when the episode started
    modes TEXT,                         -- every mode in force during it, joined by +
    UNIQUE (session_id, number)
)""",
}
# Every column but the generated ones, in table order.
COPIED = {
    "proposals": "id, session_id, prediction_id, created_at, time_s, decision_point, primitive, otp, confidence,"
    " probabilities, model_version, mode, expires_at, status, resolved_at",
    "decisions": "id, session_id, proposal_id, created_at, time_s, actor, action, proposed_primitive, proposed_otp,"
    " executed_primitive, executed_otp, reaction_time_s, details",
    "episodes": "id, session_id, number, start_time_s, end_time_s, handover_type, otp, length_s, pause_work_s,"
    " pause_storage_s, mode, modes",
}
INDEXES = {
    "proposals": "CREATE INDEX idx_proposals_session ON proposals(session_id, created_at)",
    "decisions": "CREATE INDEX idx_decisions_session ON decisions(session_id, created_at)",
    "episodes": "CREATE INDEX idx_episodes_session ON episodes(session_id, number)",
}
SHOWN = 5  # offending rows named per column


class EnumViolation(sqlite3.DatabaseError):
    """Rows hold values outside a column's vocabulary: the database is left as it was."""


def violations(db: Database) -> list[str]:
    """One line per column whose rows hold a value outside its vocabulary (empty: the CHECKs will hold)."""
    lines = []
    for table, columns in CHECKS.items():
        for column, values in columns.items():
            marks = ", ".join("?" * len(values))
            rows = db.execute(
                f"SELECT id, {column} FROM {table} WHERE {column} IS NOT NULL AND {column} NOT IN ({marks})"
                " ORDER BY rowid",
                list(values),
            ).fetchall()
            if rows:
                shown = ", ".join(f"id {k} ({v!r})" for k, v in rows[:SHOWN])
                more = f" and {len(rows) - SHOWN} more" if len(rows) > SHOWN else ""
                lines.append(f"{table}.{column} {shown}{more} (allowed: {', '.join(values)})")
    return lines


@MIGRATIONS(name="008_enum_checks", transactional=False)
def enum_checks(db: Database) -> None:
    """SQLite's documented table rebuild (lang_altertable.html#otheralter): foreign keys off, which only
    works outside a transaction, then one transaction that checks the values, rebuilds the three tables and
    checks the keys. Run again (a crash between its commit and the migration's record), it rebuilds the same
    tables again."""
    foreign_keys = db.execute("PRAGMA foreign_keys").fetchone()[0]
    db.execute("PRAGMA foreign_keys = OFF")
    try:
        with db.atomic():
            bad = violations(db)
            if bad:
                raise EnumViolation(
                    "migration 008 refused, nothing was changed: values outside their vocabulary in "
                    + "; ".join(bad)
                    + ". Correct or delete those rows (sqlite3), then open the database again"
                )
            for table, create in TABLES.items():
                db.execute(create.replace(f"CREATE TABLE {table} (", f"CREATE TABLE {table}_008 (", 1))
                db.execute(f"INSERT INTO {table}_008 ({COPIED[table]}) SELECT {COPIED[table]} FROM {table}")
                db.execute(f"DROP TABLE {table}")  # its index goes with it
                db.execute(f"ALTER TABLE {table}_008 RENAME TO {table}")
                db.execute(INDEXES[table])
            broken = db.execute("PRAGMA foreign_key_check").fetchall()
            if broken:  # cannot happen (every id is kept); raising rolls the rebuild back
                raise EnumViolation(f"migration 008: foreign keys broken by the rebuild: {broken[:SHOWN]}")
    finally:
        db.execute(f"PRAGMA foreign_keys = {int(foreign_keys)}")

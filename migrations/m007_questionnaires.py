"""007: questionnaire answers and the participant role (released; never edit).

- `questionnaire_answers`: one row per item answered on the participant's tablet, per session and
  stage (the task stage the questionnaire follows, or `before` / `end`); a changed answer adds a row
  and the newest counts.
- `auth_tokens.role` may be `participant` (the tablet: it can only read the open questionnaire and
  submit answers). SQLite cannot alter a CHECK, so the table is rebuilt with its rows.
"""

from __future__ import annotations

from sqlite_utils import Database

from migrations import MIGRATIONS


@MIGRATIONS(name="007_questionnaires")
def questionnaires(db: Database) -> None:
    db.execute("""
        CREATE TABLE questionnaire_answers (
            id INTEGER PRIMARY KEY,
            session_id INTEGER NOT NULL REFERENCES sessions(id),
            participant_id INTEGER REFERENCES participants(id),
            stage TEXT NOT NULL,
            instrument TEXT NOT NULL,
            scale TEXT NOT NULL,
            item TEXT NOT NULL,
            value REAL NOT NULL,
            author TEXT NOT NULL,
            answered_at REAL NOT NULL
        )""")
    db.execute("CREATE INDEX idx_questionnaire_answers_session ON questionnaire_answers(session_id, stage)")
    db.execute("""
        CREATE TABLE auth_tokens_007 (
            id INTEGER PRIMARY KEY,
            role TEXT NOT NULL CHECK (role IN ('operator', 'observer', 'viewer', 'participant')),
            token_hash TEXT NOT NULL UNIQUE,
            label TEXT NOT NULL DEFAULT '',
            created_at REAL NOT NULL
        )""")
    db.execute("INSERT INTO auth_tokens_007 SELECT id, role, token_hash, label, created_at FROM auth_tokens")
    db.execute("DROP TABLE auth_tokens")
    db.execute("ALTER TABLE auth_tokens_007 RENAME TO auth_tokens")

"""002: what an import needs to refuse a file twice and give every file back byte for byte.

`sessions.source_sha256` is the SHA-256 (hex) of the imported file's bytes; NULL
for live sessions and for sessions imported before this migration. Not unique:
`import --allow-duplicate` imports a file again on purpose.
`sessions.fact_final_newline` is 0 when the imported file's last row had no line
ending (export leaves it off too).
"""

from __future__ import annotations

from sqlite_utils import Database

from migrations import MIGRATIONS


@MIGRATIONS(name="002_import_hash")
def import_hash(db: Database) -> None:
    db.execute("ALTER TABLE sessions ADD COLUMN source_sha256 TEXT")
    db.execute("CREATE INDEX idx_sessions_source_sha256 ON sessions(source_sha256)")
    db.execute("ALTER TABLE sessions ADD COLUMN fact_final_newline INTEGER NOT NULL DEFAULT 1")

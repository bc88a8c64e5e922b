"""002: the content hash of an imported FACT file, so the same file is not imported twice by accident.

`sessions.source_sha256` is the SHA-256 (hex) of the imported file's bytes; NULL
for live sessions and for sessions imported before this migration. Not unique:
`import --allow-duplicate` imports a file again on purpose.
"""

from __future__ import annotations

from sqlite_utils import Database

from migrations import MIGRATIONS


@MIGRATIONS(name="002_import_hash")
def import_hash(db: Database) -> None:
    db.execute("ALTER TABLE sessions ADD COLUMN source_sha256 TEXT")
    db.execute("CREATE INDEX idx_sessions_source_sha256 ON sessions(source_sha256)")

"""Schema migrations for the study record (sqlite-utils `Migrations`).

Released migrations are never edited: add a new numbered module and import it
below. `MIGRATIONS.apply(db)` runs the pending ones, each in a transaction with
its record in `_sqlite_migrations`, so applying twice is a no-op.
"""

from __future__ import annotations

from sqlite_utils import Database
from sqlite_utils.migrations import Migrations

MIGRATIONS = Migrations("handover-console")

# Importing registers each migration, in order.
from migrations import m001_study_record  # noqa: E402,F401,I001  (one line per migration, in order)
from migrations import m002_import_hash  # noqa: E402,F401
from migrations import m003_people_modes  # noqa: E402,F401
from migrations import m004_record_journal  # noqa: E402,F401
from migrations import m007_questionnaires  # noqa: E402,F401
from migrations import m008_enum_checks  # noqa: E402,F401


def migration_names() -> list[str]:
    """Every registered migration's name, in order: all of them are pending on an empty database
    (sqlite-utils' public `pending`, read-only; `Migrations` keeps its list private)."""
    return [m.name for m in MIGRATIONS.pending(Database(memory=True))]


SCHEMA_VERSION = len(migration_names())

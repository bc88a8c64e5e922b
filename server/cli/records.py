"""`handover-console import`, `export` (FACT CSV + corrections) and `db info`: the study record's files.

`DB_HELP` and `database_arg` are the `--db` option every subcommand that opens the record shares."""

from __future__ import annotations

import argparse
from pathlib import Path

DB_HELP = "study database (default: $HANDOVER_DATABASE, else data/handover.db)"


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "import", help="bring FACT CSV sessions (or ROS 1 bags) into the study database"
    )
    p.add_argument("files", nargs="+", metavar="FILE.csv|SESSION.bag")
    p.add_argument("--db", help=DB_HELP + "; created if missing")
    p.add_argument("--participant", help="participant code (default: from the file name, p1_... -> p1)")
    p.add_argument(
        "--ros-config",
        metavar="FILE.toml",
        help="for .bag files: topics, frames and arm poses of the ROS backend's config (docs/ROBOTS.md)",
    )
    p.add_argument(
        "--allow-duplicate",
        action="store_true",
        help="import a file even if the same bytes were imported before (refused by default)",
    )
    p.set_defaults(func=_import)

    p = subparsers.add_parser("export", help="write a session as a FACT CSV")
    p.add_argument("session", type=int, metavar="SESSION")
    p.add_argument("--out", required=True, metavar="FILE.csv")
    p.add_argument("--db", help=DB_HELP)
    p.add_argument(
        "--clean-header",
        action="store_true",
        help="148 plain column names instead of the published quirky header",
    )
    p.add_argument(
        "--corrections", metavar="FILE.csv", help="corrections file (default: <out stem>.corrections.csv)"
    )
    p.set_defaults(func=_export)


def register_db(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("db", help="inspect the study database")
    sub = p.add_subparsers(dest="db_command", required=True)
    info = sub.add_parser("info", help="schema version and row counts")
    info.add_argument("--db", help=DB_HELP)
    info.set_defaults(func=_db_info)


def database_arg(command: str, explicit: str | None) -> Path:
    """The database a command uses (--db, else HANDOVER_DATABASE, else the default); a bad variable exits."""
    from server.settings import SettingsError, database_path

    try:
        return database_path(explicit)
    except SettingsError as exc:
        raise SystemExit(f"handover-console {command}: error: {exc}") from None


def _import(args: argparse.Namespace) -> int:
    from policy.fact_csv import FactFormatError
    from robot_bridge.ros.bag_import import BagImportError, fact_file_for
    from robot_bridge.ros.config import RosConfigError, load_ros_config
    from server.fact_io import import_fact_file
    from server.store import StoreError, open_store

    try:  # before the database: a bad config file creates nothing
        ros_config = load_ros_config(Path(args.ros_config)) if args.ros_config else None
    except RosConfigError as exc:
        raise SystemExit(f"handover-console import: error: {exc}") from None
    db = database_arg("import", args.db)
    new_database = not db.exists()
    try:
        store = open_store(db)
    except StoreError as exc:
        raise SystemExit(f"handover-console import: error: {exc}") from None
    if new_database:
        print(f"created the study database {db}")
    failed = 0
    for path in args.files:
        try:
            # a ROS .bag becomes a FACT CSV first (docs/ROBOTS.md)
            with fact_file_for(path, ros_config) as fact_path:
                session_id = import_fact_file(
                    store, fact_path, participant_code=args.participant, allow_duplicate=args.allow_duplicate
                )
        except (FactFormatError, BagImportError) as exc:
            failed += 1
            print(f"not imported: {exc}")
            continue
        rows = store.db.execute("SELECT count(*) FROM frames WHERE session_id = ?", [session_id]).fetchone()[
            0
        ]
        print(f"imported {path} as session {session_id} ({rows} rows)")
    store.close()
    if failed == len(args.files) and new_database:  # nothing imported: leave no empty database behind
        for suffix in ("", "-wal", "-shm"):
            Path(f"{db}{suffix}").unlink(missing_ok=True)
        print(f"removed the empty study database {db}")
    if failed:
        raise SystemExit(f"handover-console import: error: {failed} of {len(args.files)} files not imported")
    return 0


def _export(args: argparse.Namespace) -> int:
    from server.corrections import export_session
    from server.fact_io import OutputPathError
    from server.store import StoreError, open_existing_store

    try:
        store = open_existing_store(database_arg("export", args.db))
    except StoreError as exc:
        raise SystemExit(f"handover-console export: error: {exc}") from None
    try:
        out, corrections = export_session(
            store,
            args.session,
            args.out,
            header="clean" if args.clean_header else "quirky",
            corrections=args.corrections,
        )
    except (StoreError, OutputPathError) as exc:
        raise SystemExit(f"handover-console export: error: {exc}") from None
    except OSError as exc:  # while writing: disk full, a file system that refuses the name...
        where = exc.filename or args.out
        raise SystemExit(f"handover-console export: error: {where}: {exc.strerror}") from None
    finally:
        store.close()
    print(f"wrote {out}")
    print(f"wrote {corrections}")
    return 0


def _db_info(args: argparse.Namespace) -> int:
    from migrations import SCHEMA_VERSION
    from server.store import StoreError, open_existing_store

    db = database_arg("db info", args.db)
    try:
        store = open_existing_store(db, migrate=False)  # reports the file as it is
        try:
            version, counts = store.schema_version(), store.counts()
        finally:
            store.close()
    except StoreError as exc:
        raise SystemExit(f"handover-console db info: error: {exc}") from None
    print(f"database: {db}")
    print(f"schema version: {version} (this release: {SCHEMA_VERSION})")
    for table, count in counts.items():
        print(f"  {table:<12} {count:>10}")
    return 0

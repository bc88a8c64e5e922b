"""Server-side subcommands: import, export, db info (and serve/demo, added by the server)."""

from __future__ import annotations

import argparse
import os

DEFAULT_DB = os.environ.get("HANDOVER_DB", "data/handover.db")


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("import", help="bring FACT CSV sessions into the study database")
    p.add_argument("files", nargs="+", metavar="FILE.csv")
    p.add_argument("--db", default=DEFAULT_DB, help=f"study database (default {DEFAULT_DB}, env HANDOVER_DB)")
    p.add_argument("--participant", help="participant code (default: from the file name, p1_... -> p1)")
    p.set_defaults(func=_import)

    p = subparsers.add_parser("export", help="write a session as a FACT CSV")
    p.add_argument("session", type=int, metavar="SESSION")
    p.add_argument("--out", required=True, metavar="FILE.csv")
    p.add_argument("--db", default=DEFAULT_DB)
    p.add_argument("--clean-header", action="store_true", help="148 plain column names instead of the published quirky header")
    p.set_defaults(func=_export)

    p = subparsers.add_parser("db", help="inspect the study database")
    sub = p.add_subparsers(dest="db_command", required=True)
    info = sub.add_parser("info", help="schema version and row counts")
    info.add_argument("--db", default=DEFAULT_DB)
    info.set_defaults(func=_db_info)


def _import(args: argparse.Namespace) -> int:
    from policy.fact_csv import FactFormatError
    from server.fact_io import import_fact_file
    from server.store import open_store

    store = open_store(args.db)
    failed = 0
    for path in args.files:
        try:
            session_id = import_fact_file(store, path, participant_code=args.participant)
        except FactFormatError as exc:
            failed += 1
            print(f"not imported: {exc}")
            continue
        rows = store.db.execute("SELECT count(*) FROM frames WHERE session_id = ?", [session_id]).fetchone()[0]
        print(f"imported {path} as session {session_id} ({rows} rows)")
    if failed:
        raise SystemExit(f"handover-console import: error: {failed} of {len(args.files)} files not imported")
    return 0


def _export(args: argparse.Namespace) -> int:
    from server.fact_io import export_fact_file
    from server.store import StoreError, open_store

    store = open_store(args.db)
    try:
        out = export_fact_file(store, args.session, args.out, header="clean" if args.clean_header else "quirky")
    except StoreError as exc:
        raise SystemExit(f"handover-console export: error: {exc}") from None
    print(f"wrote {out}")
    return 0


def _db_info(args: argparse.Namespace) -> int:
    from migrations import SCHEMA_VERSION
    from server.store import open_store

    store = open_store(args.db)
    print(f"database: {args.db}")
    print(f"schema version: {store.schema_version()} (this release: {SCHEMA_VERSION})")
    for table, count in store.counts().items():
        print(f"  {table:<12} {count:>10}")
    return 0

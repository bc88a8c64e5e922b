"""Server-side subcommands: import, export (FACT CSV + corrections), db info, serve, demo."""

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

    p = subparsers.add_parser(
        "serve", help="run the console server (settings: --config TOML and HANDOVER_* variables)"
    )
    _server_options(p)
    p.add_argument(
        "--new-tokens", action="store_true", help="replace the generated role tokens and print new login URLs"
    )
    p.set_defaults(func=_serve)

    p = subparsers.add_parser("demo", help="server + a simulated Fetch and participant + the default model")
    _server_options(p)
    p.add_argument("--robot", default="fetch1", metavar="ID")
    p.add_argument("--no-open", action="store_true", help="do not open a browser (scripted use)")
    p.add_argument(
        "--secure",
        action="store_true",
        help="run the robot link with the shipped secure configs (mutual TLS, passwords, access control)",
    )
    p.set_defaults(func=_demo)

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


def _server_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE.toml", help="settings file (see docs/API.md, Settings)")
    p.add_argument("--host", help="address to bind (default 127.0.0.1)")
    p.add_argument("--port", type=int, help="HTTP port (default 8000; 0 = any free port)")
    p.add_argument("--db", help=DB_HELP)
    p.add_argument("--zenoh-listen", action="append", metavar="ENDPOINT", help="e.g. tcp/127.0.0.1:7447")
    p.add_argument("--zenoh-connect", action="append", metavar="ENDPOINT")
    p.add_argument("--model", metavar="DIR", help="policy bundle (default: the bundled default model)")
    p.add_argument("--no-scene", action="store_true", help="no viser 3D view")


def _settings_from(args: argparse.Namespace, **extra):
    from server.settings import SettingsError, load_settings

    overrides = dict(host=args.host, port=args.port, database=args.db, zenoh_listen=args.zenoh_listen,
                     zenoh_connect=args.zenoh_connect, model_path=args.model, **extra)  # fmt: skip
    if args.no_scene:
        overrides["scene_enabled"] = False
    try:
        return load_settings(args.config, **overrides)
    except SettingsError as exc:
        raise SystemExit(f"handover-console {args.command}: error: {exc}") from None


def _run(args: argparse.Namespace, fn) -> int:
    import logging

    from server.settings import SettingsError

    try:
        logging.basicConfig(level="INFO", format="%(asctime)s %(levelname)s %(name)s: %(message)s")
        fn()
    except SettingsError as exc:
        raise SystemExit(f"handover-console {args.command}: error: {exc}") from None
    except KeyboardInterrupt:
        pass
    return 0


def _serve(args: argparse.Namespace) -> int:
    from server.serve import serve

    settings = _settings_from(args)
    return _run(args, lambda: serve(settings, rotate_tokens=args.new_tokens))


def _demo(args: argparse.Namespace) -> int:
    from server.serve import demo

    extra = {}
    if not args.model:
        from policy.bundle import default_bundle_path

        if not default_bundle_path().is_dir():
            print(
                f"note: no default model at {default_bundle_path()}; the demo proposes with the constant policy"
            )
            extra["policy"] = "constant"
    settings = _settings_from(args, **extra)
    return _run(
        args, lambda: demo(settings, robot_id=args.robot, open_browser=not args.no_open, secure=args.secure)
    )


def _import(args: argparse.Namespace) -> int:
    from policy.fact_csv import FactFormatError
    from robot_bridge.ros.bag_import import BagImportError, fact_file_for
    from server.fact_io import import_fact_file
    from server.store import StoreError, open_store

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
            with fact_file_for(path) as fact_path:  # a ROS .bag becomes a FACT CSV first (docs/ROBOTS.md)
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
        out, corrections = export_session(store, args.session, args.out, header="clean" if args.clean_header else "quirky",
                                          corrections=args.corrections)  # fmt: skip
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

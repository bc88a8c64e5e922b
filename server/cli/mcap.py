"""`handover-console export-mcap SESSION --out FILE.mcap`: a session for Foxglove (server/mcap_export.py)."""

from __future__ import annotations

import argparse

from server.cli.records import DB_HELP, database_arg


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "export-mcap", help="write a session as MCAP (robot state, pose, predictions, proposals, decisions)"
    )
    p.add_argument("session", type=int, metavar="SESSION")
    p.add_argument("--out", required=True, metavar="FILE.mcap")
    p.add_argument("--db", help=DB_HELP)
    p.set_defaults(func=_export_mcap)


def _export_mcap(args: argparse.Namespace) -> int:
    from server.fact_io import OutputPathError
    from server.mcap_export import write_mcap
    from server.store import StoreError, open_existing_store

    try:
        store = open_existing_store(database_arg("export-mcap", args.db))
    except StoreError as exc:
        raise SystemExit(f"handover-console export-mcap: error: {exc}") from None
    try:
        counts = write_mcap(store, args.session, args.out)
    except (StoreError, OutputPathError) as exc:
        raise SystemExit(f"handover-console export-mcap: error: {exc}") from None
    except OSError as exc:
        raise SystemExit(
            f"handover-console export-mcap: error: {exc.filename or args.out}: {exc.strerror}"
        ) from None
    finally:
        store.close()
    print(f"wrote {args.out}: " + ", ".join(f"{topic} {n}" for topic, n in counts.items()))
    return 0

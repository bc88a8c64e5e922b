"""`handover-console report` and `export-questionnaires`: thin layers over server.report and
server.questionnaires."""

from __future__ import annotations

import argparse
from pathlib import Path

DB_HELP = "study database (default: HANDOVER_DATABASE, else data/handover.db)"


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "report",
        help="the study report of sessions: HTML + PNG + CSV (docs/REPORT.md)",
        description="Tables, plots and the condition comparison of the chosen sessions, written to a folder.",
    )
    p.add_argument(
        "sessions",
        nargs="*",
        metavar="SESSION",
        help="session id, range (3-7), participant code or condition; none = every session",
    )
    p.add_argument(
        "--out", required=True, type=Path, metavar="DIR", help="folder for index.html, *.csv, *.png"
    )
    p.add_argument("--db", help=DB_HELP)
    p.add_argument("--seed", type=int, default=0, help="seed of the Bayesian tests' posterior draws")
    p.add_argument(
        "--model",
        metavar="BUNDLE_DIR|VERSION",
        help="also replay the sessions through this model (policy.shadow): its timing against the operator",
    )
    p.set_defaults(func=run_report)
    q = subparsers.add_parser(
        "export-questionnaires",
        help="questionnaire answers as CSV (one row per item)",
        description="Every questionnaire answer (the newest per item) of the chosen sessions as CSV.",
    )
    q.add_argument("sessions", nargs="*", metavar="SESSION", help="as for report; none = every session")
    q.add_argument("--out", required=True, type=Path, metavar="FILE.csv")
    q.add_argument("--db", help=DB_HELP)
    q.set_defaults(func=run_export_questionnaires)


def _open(command: str, args: argparse.Namespace):
    from server.cli.records import database_arg
    from server.report.record import select_sessions
    from server.store import StoreError, open_existing_store

    db = database_arg(command, args.db)
    try:
        store = open_existing_store(db)
        return store, select_sessions(store, args.sessions)
    except StoreError as exc:
        raise SystemExit(f"handover-console {command}: error: {exc}") from None


def _check_out(command: str, path: Path, folder: bool) -> None:
    if folder and path.exists() and not path.is_dir():
        raise SystemExit(f"handover-console {command}: error: {path}: exists and is not a folder")
    if not folder and path.is_dir():
        raise SystemExit(f"handover-console {command}: error: {path}: is a folder, not a file")


def run_report(args: argparse.Namespace) -> int:
    from server.report.output import write_report
    from server.report.record import load_session

    _check_out("report", args.out, folder=True)
    bundle = _bundle(args) if args.model else None
    store, ids = _open("report", args)
    try:
        sessions = [load_session(store, i) for i in ids]
        shadow = None
        if bundle is not None:
            from server.report.shadow_timing import shadow_report

            shadow = shadow_report(store, ids, bundle)
            if shadow is None:
                print("report: --model: none of the sessions has FACT frames to replay")
    finally:
        store.close()
    try:
        written = write_report(sessions, args.out, seed=args.seed, shadow=shadow)
    except OSError as exc:
        raise SystemExit(
            f"handover-console report: error: {args.out}: cannot write ({exc.strerror})"
        ) from None
    print(f"report of {len(sessions)} session(s): {written[0]} ({len(written)} files)")
    return 0


def _bundle(args: argparse.Namespace):
    from policy.bundle import BundleError, load_bundle
    from server.cli.records import database_arg

    path = Path(args.model)
    if not path.is_dir():
        from server.store import StoreError, open_existing_store

        try:
            store = open_existing_store(database_arg("report", args.db))
        except StoreError as exc:
            raise SystemExit(f"handover-console report: error: {exc}") from None
        try:
            found = store.db.execute("SELECT path FROM models WHERE version = ?", [args.model]).fetchone()
        finally:
            store.close()
        if not found:
            raise SystemExit(
                f"handover-console report: error: --model {args.model!r}: neither a bundle folder"
                " nor a registered model version"
            )
        path = Path(found[0])
    try:
        return load_bundle(path)
    except BundleError as exc:
        raise SystemExit(f"handover-console report: error: --model: {exc}") from None


def run_export_questionnaires(args: argparse.Namespace) -> int:
    from server.questionnaires import answers_csv

    _check_out("export-questionnaires", args.out, folder=False)
    store, ids = _open("export-questionnaires", args)
    try:
        text = answers_csv(store, ids)
    finally:
        store.close()
    try:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        tmp = args.out.with_name(args.out.name + ".part")
        tmp.write_text(text, encoding="utf-8")
        tmp.replace(args.out)
    except OSError as exc:
        raise SystemExit(
            f"handover-console export-questionnaires: error: {args.out}: cannot write ({exc.strerror})"
        ) from None
    print(f"{text.count(chr(10)) - 1} answer(s) -> {args.out}")
    return 0

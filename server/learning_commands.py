"""`train --from-db` and `shadow`: learning from the study record (thin layers over policy/ and training_data).

`train` itself belongs to policy/commands.py; this module adds `--from-db`
(and its options) to that parser, so `handover-console train DATA --out DIR`
keeps working unchanged and `handover-console train --from-db --out DIR`
trains on the study record instead.
"""

from __future__ import annotations

import argparse
import json
import os
import shlex
import sys
from pathlib import Path

DEFAULT_DB = os.environ.get("HANDOVER_DB", "data/handover.db")


def _error(command: str, message: str) -> SystemExit:
    return SystemExit(f"handover-console {command}: error: {message}")


def _command_line() -> str:
    return "handover-console " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def register(subparsers: argparse._SubParsersAction) -> None:
    train = subparsers.choices.get("train")
    if train is not None:
        _extend_train(train)

    p = subparsers.add_parser("shadow", help="replay logged sessions through a model and compare with the operator")
    p.add_argument("model", metavar="MODEL", help="bundle folder, or a version id registered in the database")
    p.add_argument("--sessions", nargs="*", metavar="SEL", help="session ids, ranges (3-7) or participant codes")
    p.add_argument("--files", nargs="*", default=[], metavar="FILE.csv", help="FACT files to replay (no database)")
    p.add_argument("--db", default=DEFAULT_DB, help=f"study database (default {DEFAULT_DB}, env HANDOVER_DB)")
    p.add_argument("--tolerance", type=float, default=1.0, metavar="S", help="agreement window, seconds (default 1)")
    p.add_argument("--json", type=Path, metavar="FILE", help="also write the report as JSON")
    p.set_defaults(func=run_shadow)


def _extend_train(train: argparse.ArgumentParser) -> None:
    for action in train._actions:
        if action.dest == "data":  # DATA becomes optional: --from-db replaces it
            action.nargs, action.required = "*", False
    group = train.add_argument_group("training from the study record")
    group.add_argument("--from-db", action="store_true", help="learn from the study database's sessions and decisions")
    group.add_argument("--db", default=DEFAULT_DB, help=f"with --from-db: the database (default {DEFAULT_DB})")
    group.add_argument("--sessions", nargs="*", metavar="SEL", help="with --from-db: session ids, ranges or participant codes")
    group.add_argument("--base", type=Path, metavar="MODEL_DIR", help="with --from-db: parent bundle (its thresholds are kept)")
    group.add_argument("--keep-bad", action="store_true", help="with --from-db: keep episodes the observer rated BAD")
    original = train.get_default("func")

    def dispatch(args: argparse.Namespace) -> int:
        if args.from_db:
            return run_train_from_db(args)
        if not args.data:
            raise _error("train", "give FACT files or folders (DATA), or --from-db")
        return original(args)

    train.set_defaults(func=dispatch)


def run_train_from_db(args: argparse.Namespace) -> int:
    from policy.bundle import BundleError, load_bundle
    from policy.retrain import LabelRules, label_summary, retrain_bundle
    from policy.train import preset_named
    from server.store import StoreError, open_store
    from server.training_data import decision_logs, register_model

    if args.data:
        raise _error("train", "--from-db reads the database; do not also give DATA files")
    if args.out.exists() and any(args.out.iterdir()):
        raise _error("train", f"{args.out} already exists and is not empty (bundles are immutable; pick a new folder)")
    if not Path(args.db).is_file():
        raise _error("train", f"no database at {args.db}")
    try:
        parent = load_bundle(args.base) if args.base else None
    except BundleError as exc:
        raise _error("train", str(exc)) from None
    store = open_store(args.db)
    try:
        logs = decision_logs(store, args.sessions)
        rules = LabelRules(quality_weight={"GOOD": 1.0, "NEUTRAL": 1.0, "BAD": 1.0}) if args.keep_bad else LabelRules()
        summary = label_summary(logs, rules)
        print(f"learning from {len(logs)} session(s): {', '.join(log.name for log in logs)}")
        for classifier, counts in summary.items():
            print(f"  {classifier:<18} {counts['sources']}  dropped by observer: {counts['dropped_by_observer']}")
        bundle = retrain_bundle(
            logs, args.out, preset_named(args.preset), parent=parent, rules=rules, seed=args.seed,
            command=_command_line(), progress=not args.quiet,
        )  # fmt: skip
        register_model(store, bundle)
    except (StoreError, BundleError, ValueError) as exc:
        raise _error("train", str(exc)) from None
    finally:
        store.close()
    print(f"wrote model bundle {bundle.version} (parent {bundle.manifest.parent_version}) to {args.out}")
    return 0


def _resolve_model(model: str, db: str) -> Path:
    path = Path(model)
    if path.is_dir():
        return path
    if Path(db).is_file():
        from server.store import open_store

        store = open_store(db)
        try:
            found = store.db.execute("SELECT path FROM models WHERE version = ?", [model]).fetchone()
        finally:
            store.close()
        if found:
            return Path(found[0])
    raise _error("shadow", f"{model!r} is neither a bundle folder nor a model version registered in {db}")


def run_shadow(args: argparse.Namespace) -> int:
    from policy.bundle import BundleError, load_bundle
    from policy.decision_log import logs_from_sessions
    from policy.fact_csv import FactFormatError, read_fact_csv
    from policy.shadow import shadow_evaluate, shadow_markdown

    try:
        bundle = load_bundle(_resolve_model(args.model, args.db))
    except BundleError as exc:
        raise _error("shadow", str(exc)) from None
    logs = []
    if args.files:
        try:
            logs += logs_from_sessions(read_fact_csv(f) for f in args.files)
        except (FactFormatError, OSError) as exc:
            raise _error("shadow", str(exc)) from None
    if args.sessions is not None or not args.files:
        from server.store import StoreError, open_store
        from server.training_data import decision_logs

        if not Path(args.db).is_file():
            raise _error("shadow", f"no database at {args.db} (or give --files FACT.csv)")
        store = open_store(args.db)
        try:
            logs += decision_logs(store, args.sessions)
        except StoreError as exc:
            raise _error("shadow", str(exc)) from None
        finally:
            store.close()
    try:
        report = shadow_evaluate(bundle, logs, tolerance_s=args.tolerance, late_slack_s=max(3.0, args.tolerance))
    except ValueError as exc:
        raise _error("shadow", str(exc)) from None
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report.as_dict(), indent=1) + "\n")
    print(shadow_markdown(report))
    return 0

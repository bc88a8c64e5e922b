"""`handover-console train`, `shadow`, `personalise` and `personalise-eval`: learning from FACT files and
the study record (thin layers over policy/ and server/training_data.py).

The one `train` parser is here, because only server/ sees both the FACT files and the study record:
`train DATA --out DIR` trains on FACT files (policy.cli.run_train), `train --from-db --out DIR` on the
record's sessions and decisions. `cv` and `cv-compare` are policy/cli.py's, registered in between so
`--help` lists them after `train`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import policy.cli
from server.cli.records import DB_HELP, database_arg


def _error(command: str, message: str) -> SystemExit:
    return SystemExit(f"handover-console {command}: error: {message}")


def _open_study(command: str, db: str | Path):
    """The study database for reading: a missing file or one that is not a study record exits with a line."""
    from server.store import StoreError, open_existing_store

    try:
        return open_existing_store(db)
    except StoreError as exc:
        raise _error(command, str(exc)) from None


def register(subparsers: argparse._SubParsersAction) -> None:
    _register_train(subparsers)
    policy.cli.register(subparsers)  # cv, cv-compare

    p = subparsers.add_parser(
        "shadow", help="replay logged sessions through a model and compare with the operator"
    )
    p.add_argument("model", metavar="MODEL", help="bundle folder, or a version id registered in the database")
    p.add_argument(
        "--sessions", nargs="*", metavar="SEL", help="session ids, ranges (3-7) or participant codes"
    )
    p.add_argument(
        "--files", nargs="*", default=[], metavar="FILE.csv", help="FACT files to replay (no database)"
    )
    p.add_argument("--db", help=DB_HELP)
    p.add_argument(
        "--tolerance", type=float, default=1.0, metavar="S", help="agreement window, seconds (default 1)"
    )
    p.add_argument("--json", type=Path, metavar="FILE", help="also write the report as JSON")
    p.add_argument(
        "--plot", type=Path, metavar="FILE.png", help="histogram of timing errors per decision point"
    )
    p.set_defaults(func=run_shadow)

    p = subparsers.add_parser(
        "personalise", help="adapt a model to one participant from their earlier episodes"
    )
    p.add_argument(
        "--base", required=True, type=Path, metavar="MODEL_DIR", help="the generic bundle to start from"
    )
    p.add_argument(
        "--out", required=True, type=Path, metavar="MODEL_DIR", help="new bundle folder (must not exist)"
    )
    p.add_argument("--participant", required=True, metavar="CODE", help="participant code, e.g. p07")
    p.add_argument(
        "--files", nargs="*", default=[], metavar="FILE.csv", help="their FACT files (else: the database)"
    )
    p.add_argument("--db", help=DB_HELP)
    p.add_argument(
        "--before-episode", type=int, metavar="N", help="use only episodes before N of the last session"
    )
    p.add_argument("--method", choices=("finetune", "prior", "both"), default="both")
    p.add_argument(
        "--max-seconds", type=float, default=20.0, help="compute cap per classifier (default 20 s)"
    )
    p.set_defaults(func=run_personalise)

    p = subparsers.add_parser(
        "personalise-eval", help="OTP accuracy per fifth of episodes: generic vs personalised"
    )
    p.add_argument(
        "data",
        nargs="*",
        metavar="DATA",
        help="FACT files or folders, one per participant (file order = folds)",
    )
    p.add_argument("--preset", choices=("fast", "paper"), default="fast")
    p.add_argument(
        "--replot",
        type=Path,
        metavar="FILE.json",
        help="draw --plot from an earlier run's --json instead of running (no DATA)",
    )
    p.add_argument(
        "--method",
        action="append",
        choices=("finetune", "prior", "both"),
        help="adaptation(s) to score on the same generic models (repeatable; default both)",
    )
    p.add_argument(
        "--schedule",
        action="append",
        choices=("fifth", "online"),
        help="when each --method adapts: once before each fifth on the fifths before it, or online before "
        "every episode on all earlier ones (repeatable; default fifth)",
    )
    p.add_argument(
        "--every-episodes",
        type=int,
        default=2,
        metavar="K",
        help="online: fine-tune every K episodes, the prior recalibration before every episode (default 2, "
        "about the console's hot swap every 3 minutes)",
    )
    p.add_argument(
        "--variant",
        action="append",
        default=[],
        metavar="KEY=VALUE,...",
        help="one more adaptation to score: PersonaliseConfig fields and every=K|fifth, e.g. "
        "method=prior,prior_half_life=2,every=1 (repeatable)",
    )
    p.add_argument(
        "--max-seconds",
        type=float,
        default=20.0,
        help="fine-tune compute cap per update (default 20 s; inf: epochs only)",
    )
    p.add_argument("--max-epochs", type=int, default=20, help="fine-tune epochs per update (default 20)")
    p.add_argument("--folds", type=int, default=5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path, metavar="FILE")
    p.add_argument("--plot", type=Path, metavar="FILE.png", help="bar chart of accuracy per fifth")
    p.add_argument("--threads", type=int, metavar="N", help="torch threads per fit (default: 1)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run_personalise_eval)


def _register_train(subparsers: argparse._SubParsersAction) -> None:
    train = subparsers.add_parser("train", help="train the four policy classifiers into a new model bundle")
    train.add_argument(  # optional: --from-db replaces it
        "data", nargs="*", default=None, metavar="DATA", help="FACT CSV files or folders of them"
    )
    train.add_argument(
        "--out", required=True, type=Path, metavar="MODEL_DIR", help="new bundle folder (must not exist)"
    )
    train.add_argument("--preset", choices=("fast", "paper"), default="fast")
    train.add_argument("--seed", type=int, default=0)
    train.add_argument("--parent", metavar="VERSION", help="version id of the bundle this one derives from")
    train.add_argument(
        "--cv-json",
        type=Path,
        action="append",
        metavar="FILE",
        help="`cv --json` report(s) to record in the manifest (repeatable, merged); read when the bundle is "
        "written, so the CV may still be running while training starts",
    )
    train.add_argument("--threads", type=int, metavar="N", help="torch threads per fit (default: 1)")
    policy.cli.add_recipe_options(train)
    from policy.temporal import CONTEXT_RULES

    train.add_argument(
        "--context",
        choices=tuple(CONTEXT_RULES),
        help="temporal context for an ensemble's logistic and boosting members (policy.temporal; the runner "
        "keeps the frames it needs); needs body-v1 and --otp-oversampling none (default: none)",
    )
    train.add_argument("--quiet", action="store_true", help="no progress bars")

    group = train.add_argument_group("training from the study record")
    group.add_argument(
        "--from-db", action="store_true", help="learn from the study database's sessions and decisions"
    )
    group.add_argument("--db", help="with --from-db: the " + DB_HELP)
    group.add_argument(
        "--sessions",
        nargs="*",
        metavar="SEL",
        help="with --from-db: session ids, ranges or participant codes",
    )
    group.add_argument(
        "--base",
        type=Path,
        metavar="MODEL_DIR",
        help="with --from-db: parent bundle (its thresholds are kept)",
    )
    group.add_argument(
        "--keep-bad", action="store_true", help="with --from-db: keep episodes the observer rated BAD"
    )
    train.set_defaults(func=run_train)


def run_train(args: argparse.Namespace) -> int:
    if args.from_db:
        return run_train_from_db(args)
    if not args.data:
        raise _error("train", "give FACT files or folders (DATA), or --from-db")
    return policy.cli.run_train(args)


def run_train_from_db(args: argparse.Namespace) -> int:
    from policy.bundle import BundleError, load_bundle
    from policy.retrain import LabelRules, label_summary, retrain_bundle
    from policy.train import preset_named
    from server.store import StoreError
    from server.training_data import decision_logs, register_model

    args.db = database_arg("train", args.db)
    if args.data:
        raise _error("train", "--from-db reads the database; do not also give DATA files")
    if args.out.exists() and any(args.out.iterdir()):
        raise _error(
            "train", f"{args.out} already exists and is not empty (bundles are immutable; pick a new folder)"
        )
    if not Path(args.db).is_file():
        raise _error("train", f"no database at {args.db}")
    try:
        parent = load_bundle(args.base) if args.base else None
    except BundleError as exc:
        raise _error("train", str(exc)) from None
    store = _open_study("train", args.db)
    try:
        logs = decision_logs(store, args.sessions)
        rules = (
            LabelRules(quality_weight={"GOOD": 1.0, "NEUTRAL": 1.0, "BAD": 1.0})
            if args.keep_bad
            else LabelRules()
        )
        summary = label_summary(logs, rules)
        print(f"learning from {len(logs)} session(s): {', '.join(log.name for log in logs)}")
        for classifier, counts in summary.items():
            print(
                f"  {classifier:<18} {counts['sources']}  dropped by observer: {counts['dropped_by_observer']}"
            )
        bundle = retrain_bundle(
            logs,
            args.out,
            preset_named(args.preset),
            parent=parent,
            rules=rules,
            seed=args.seed,
            command=policy.cli.command_line(),
            progress=not args.quiet,
            threads=args.threads,
        )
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
        store = _open_study("shadow", db)
        try:
            found = store.db.execute("SELECT path FROM models WHERE version = ?", [model]).fetchone()
        finally:
            store.close()
        if found:
            return Path(found[0])
    raise _error("shadow", f"{model!r} is neither a bundle folder nor a model version registered in {db}")


def run_shadow(args: argparse.Namespace) -> int:
    from policy.bundle import BundleError, load_bundle
    from policy.shadow import shadow_evaluate, shadow_markdown

    args.db = database_arg("shadow", args.db)
    try:
        bundle = load_bundle(_resolve_model(args.model, args.db))
    except BundleError as exc:
        raise _error("shadow", str(exc)) from None
    logs = _fact_logs("shadow", args.files) if args.files else []
    if args.sessions is not None or not args.files:
        from server.store import StoreError
        from server.training_data import decision_logs

        if not Path(args.db).is_file():
            raise _error("shadow", f"no database at {args.db} (or give --files FACT.csv)")
        store = _open_study("shadow", args.db)
        try:
            logs += decision_logs(store, args.sessions)
        except StoreError as exc:
            raise _error("shadow", str(exc)) from None
        finally:
            store.close()
    try:
        report = shadow_evaluate(
            bundle, logs, tolerance_s=args.tolerance, late_slack_s=max(3.0, args.tolerance)
        )
    except ValueError as exc:
        raise _error("shadow", str(exc)) from None
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report.as_dict(), indent=1) + "\n")
    if args.plot:
        from policy.png_plot import histograms

        errors = {name: p.errors_s for name, p in report.points.items() if p.errors_s}
        bins = [x / 2 for x in range(-16, 9)]  # -8 .. +4 s in 0.5 s bins (clipped at the ends)
        histograms(
            args.plot,
            f"Timing error, model {report.model_version} (policy - operator)",
            errors,
            bins,
            "seconds",
        )
    print(shadow_markdown(report))
    return 0


def _fact_logs(command: str, files: list[str]):
    from policy.dataset import resolve_data_paths
    from policy.decision_log import logs_from_sessions
    from policy.fact_csv import FactFormatError, read_fact_csv

    try:
        return logs_from_sessions(read_fact_csv(p) for p in resolve_data_paths(files))
    except (FactFormatError, OSError, ValueError) as exc:
        raise _error(command, str(exc)) from None


def run_personalise(args: argparse.Namespace) -> int:
    from policy.bundle import BundleError, load_bundle
    from policy.personalise import PersonaliseConfig, personalise_bundle

    args.db = database_arg("personalise", args.db)
    if args.out.exists() and any(args.out.iterdir()):
        raise _error("personalise", f"{args.out} already exists and is not empty (bundles are immutable)")
    try:
        base = load_bundle(args.base)
    except BundleError as exc:
        raise _error("personalise", str(exc)) from None
    store = None
    if args.files:
        logs = _fact_logs("personalise", args.files)
        limits = [None] * len(logs)
    else:
        from server.store import StoreError
        from server.training_data import participant_logs

        if not Path(args.db).is_file():
            raise _error("personalise", f"no database at {args.db} (or give --files FACT.csv)")
        store = _open_study("personalise", args.db)
        try:
            # The console's selection (POST /api/models/personalise): in a session still being recorded,
            # only the episodes that have ended.
            logs, limits = participant_logs(store, args.participant)
        except StoreError as exc:
            store.close()
            raise _error("personalise", str(exc)) from None
    if args.before_episode is not None and logs:
        limits[-1] = min(x for x in (limits[-1], args.before_episode) if x is not None)
    try:
        config = PersonaliseConfig(method=args.method, max_seconds=args.max_seconds)
        bundle = personalise_bundle(
            base, logs, args.out, args.participant, limits, config, command=policy.cli.command_line()
        )
        if store is not None:
            from server.training_data import register_model

            register_model(store, bundle, participant_code=args.participant)
    except (BundleError, ValueError) as exc:
        raise _error("personalise", str(exc)) from None
    finally:
        if store is not None:
            store.close()
    seconds = bundle.manifest.training_data.get("seconds")
    print(
        f"wrote personalised bundle {bundle.version} for {args.participant} (parent {base.version}) "
        f"to {args.out} in {seconds} s"
    )
    return 0


def run_personalise_eval(args: argparse.Namespace) -> int:
    import dataclasses

    from policy.personalise import PersonaliseConfig
    from policy.personalise_eval import (
        PAPER_GENERIC_BY_FIFTH,
        Schedule,
        evaluate_personalisation,
        personalisation_markdown,
        schedule_from_text,
    )
    from policy.train import preset_named

    if args.replot:
        return _replot_personalise_eval(args)
    if not args.data:
        raise _error(
            "personalise-eval", "DATA: give the FACT files or folders to evaluate on (or --replot FILE)"
        )
    logs = _fact_logs("personalise-eval", args.data)
    base = PersonaliseConfig(seed=args.seed, max_seconds=args.max_seconds, max_epochs=args.max_epochs)
    try:
        configs = {
            m if s == "fifth" else f"{m}, online/{args.every_episodes}": Schedule(
                dataclasses.replace(base, method=m), None if s == "fifth" else args.every_episodes
            )
            for s in (args.schedule or ["fifth"])
            for m in (args.method or (["both"] if not args.variant else []))
        }
        configs |= {text: schedule_from_text(text, base) for text in args.variant}
        result = evaluate_personalisation(
            logs,
            preset_named(args.preset),
            configs,
            folds=args.folds,
            seed=args.seed,
            progress=not args.quiet,
            threads=args.threads,
        )
    except ValueError as exc:
        raise _error("personalise-eval", str(exc)) from None
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result.as_dict(), indent=1) + "\n")
    if args.plot:
        _plot_by_fifth(
            args.plot,
            {
                "paper, generic": list(PAPER_GENERIC_BY_FIFTH),
                "generic": result.generic.percent,
                **{f"personalised ({m})": s.percent for m, s in result.personalised.items()},
            },
        )
    print(personalisation_markdown(result, policy.cli.command_line()))
    return 0


def _plot_by_fifth(path: Path, series: dict) -> None:
    from policy.png_plot import grouped_bars

    title = "OTP accuracy per fifth of each participant's episodes"
    grouped_bars(path, title, [f"fifth {n + 1}" for n in range(5)], series)


def _replot_personalise_eval(args: argparse.Namespace) -> int:
    """The chart of an earlier run from its --json (the same series a run draws)."""
    if args.data or not args.plot:
        raise _error("personalise-eval", "--replot FILE.json draws --plot FILE.png from a saved run: no DATA")
    try:
        percent = json.loads(args.replot.read_text())["otp_accuracy_by_fifth_pct"]
        series = {"paper, generic": percent["paper_generic"], "generic": percent["generic"]}
        series |= {name: v for name, v in percent.items() if name.startswith("personalised")}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise _error(
            "personalise-eval", f"--replot {args.replot}: not a personalise-eval --json file ({exc})"
        ) from None
    _plot_by_fifth(args.plot, series)
    print(f"wrote {args.plot} from {args.replot}")
    return 0

"""`handover-console cv` and `cv-compare`, and `train` on FACT files: thin layers over policy.fit, policy.cv and
policy.report_compare. The one `train` parser is server/cli/learning.py's (it also learns from the study record)."""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path


def _error(command: str, message: str) -> SystemExit:
    return SystemExit(f"handover-console {command}: error: {message}")


def add_recipe_options(parser: argparse.ArgumentParser) -> None:
    from policy.features import FEATURE_RULES, MODELS, OTP_OVERSAMPLING
    from policy.labels import LABEL_RULES

    parser.add_argument(
        "--features",
        choices=FEATURE_RULES,
        help="feature rule (policy.features; default: raw-v1 for the paper preset, body-v1 otherwise)",
    )
    parser.add_argument(
        "--augment",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="random scale / stretch / shift / rotation of training windows (default: off for paper, on otherwise)",
    )
    parser.add_argument(
        "--otp-oversampling",
        choices=OTP_OVERSAMPLING,
        help="published: LEFT doubled + mirrored into RIGHT; left: LEFT doubled only; none "
        "(default: published for paper, none otherwise)",
    )
    parser.add_argument(
        "--labels",
        choices=LABEL_RULES,
        help="label rule (policy.labels): published: the 5 s before each key time are go; exchange: transfer "
        "complete is go only once the participant's hand withdrew (default: published for paper, exchange "
        "otherwise)",
    )
    parser.add_argument(
        "--model-kind",
        choices=MODELS,
        help="what train puts in the bundle per classifier: cnn, or ensemble (the CNN, the logistic baseline and "
        "gradient boosting, probabilities averaged; default: cnn for paper, ensemble otherwise; cv records it only)",
    )


def labels_from_args(args: argparse.Namespace) -> str:
    from policy.labels import labels_for_preset

    return getattr(args, "labels", None) or labels_for_preset(args.preset)


def recipe_from_args(args: argparse.Namespace):
    from policy.features import FeatureRecipe, recipe_for_preset

    default = recipe_for_preset(args.preset)
    oversampling = args.otp_oversampling or default.otp_oversampling
    if getattr(args, "no_otp_oversampling", False):
        oversampling = "none"
    return FeatureRecipe(
        args.features or default.rule,
        augment=default.augment if args.augment is None else args.augment,
        otp_oversampling=oversampling,
        model=getattr(args, "model_kind", None) or default.model,
        context=getattr(args, "context", None) or default.context,  # `train` only
    )


def register(subparsers: argparse._SubParsersAction) -> None:
    """`cv` and `cv-compare` (`train`, which also learns from the study record, is server/cli/learning.py's)."""
    cv = subparsers.add_parser("cv", help="5-fold cross-validation of the policy classifiers")
    cv.add_argument(
        "data", nargs="+", metavar="DATA", help="FACT CSV files or folders of them (file order = fold order)"
    )
    cv.add_argument(
        "--by",
        choices=("participant", "episode", "both", "none"),
        default="both",
        help="CV scheme(s); none: only the --heldout evaluation",
    )
    cv.add_argument("--preset", choices=("fast", "paper"), default="fast")
    cv.add_argument("--seed", type=int, default=0)
    cv.add_argument("--baseline", action="store_true", help="also fit the logistic-regression baseline")
    cv.add_argument(
        "--models",
        action="append",
        choices=("logistic", "hgb", "ensemble"),
        metavar="NAME",
        help="also score these beside the CNN (repeatable): logistic, hgb (gradient boosting), ensemble "
        "(mean of CNN, logistic and hgb probabilities)",
    )
    cv.add_argument(
        "--heldout",
        action="append",
        metavar="DIR",
        help="FACT files or folders of another population: train on all of DATA, report accuracy there too",
    )
    cv.add_argument(
        "--classifier", action="append", metavar="NAME", help="only these classifiers (repeatable)"
    )
    cv.add_argument(
        "--fold", action="append", type=int, metavar="N", help="only test these folds, 1-5 (repeatable)"
    )
    cv.add_argument(
        "--no-otp-oversampling",
        action="store_true",
        help="ablation: train OTP without over-sampling (same as --otp-oversampling none)",
    )
    add_recipe_options(cv)
    cv.add_argument("--threads", type=int, metavar="N", help="torch threads per fit (default: 1)")
    cv.add_argument(
        "--trainer",
        choices=("auto", "stacked", "separate"),
        default="auto",
        help="stacked: train all folds' fits (of all schemes asked for) together in one lockstep stack, each as it "
        "would train alone; separate: fold by fold; auto (default): stacked on 2+ cores (two processes), "
        "otherwise for small-batch presets such as paper",
    )
    cv.add_argument(
        "--json",
        type=Path,
        metavar="FILE",
        help="figures as JSON (while running: FILE.partial.json, fits done so far)",
    )
    cv.add_argument(
        "--report", type=Path, metavar="FILE.md", help="Markdown report (while running: FILE.partial.md)"
    )
    cv.add_argument("--quiet", action="store_true", help="no progress bars")
    cv.set_defaults(func=run_cv)

    compare = subparsers.add_parser(
        "cv-compare", help="how close one preset's CV accuracy is to another's, fold by fold"
    )
    compare.add_argument(
        "reports", nargs="+", type=Path, metavar="REPORT.json", help="`cv --json` files (any schemes)"
    )
    compare.add_argument(
        "--reference", default="paper", help="the preset the others are compared to (default: paper)"
    )
    compare.add_argument("--out", type=Path, metavar="FILE.md", help="also write the table here")
    compare.set_defaults(func=run_cv_compare)


def load_data(command: str, data: list[str], quiet: bool, labels: str = "published"):
    from policy.dataset import PolicyData
    from policy.fact_csv import FactFormatError

    try:
        return PolicyData.load(data, progress=not quiet, labels=labels)
    except (FactFormatError, ValueError) as exc:
        raise _error(command, str(exc)) from None


def command_line() -> str:
    return "handover-console " + " ".join(shlex.quote(a) for a in sys.argv[1:])


def run_train(args: argparse.Namespace) -> int:
    """`train DATA --out DIR`: a bundle from FACT files, with its recommended proposal floor on the same
    sessions (policy.proposal_floor)."""
    from policy.bundle import BundleError
    from policy.fit import train_bundle
    from policy.proposal_floor_cli import train_with_floor
    from policy.train import preset_named

    if args.out.exists() and any(args.out.iterdir()):
        raise _error(
            "train", f"{args.out} already exists and is not empty (bundles are immutable; pick a new folder)"
        )
    for path in args.cv_json or []:
        if not path.parent.is_dir():
            raise _error("train", f"--cv-json {path}: folder {path.parent} does not exist")
    data = load_data("train", args.data, args.quiet, labels_from_args(args))
    try:
        bundle = train_with_floor(
            args,
            lambda folder: train_bundle(
                data,
                folder,
                preset_named(args.preset),
                args.seed,
                parent_version=args.parent,
                cv_metrics=lambda: _read_cv_reports(args.cv_json),
                command=command_line(),
                progress=not args.quiet,
                threads=args.threads,
                recipe=recipe_from_args(args),
            ),
        )
    except (BundleError, ValueError) as exc:
        raise _error("train", str(exc)) from None
    print(f"wrote model bundle {bundle.version} to {args.out}")
    return 0


def _read_cv_reports(paths: list[Path] | None, wait_s: float = 3600.0) -> dict | None:
    """Merge the CV reports, waiting (with a message) for any that a running `cv` has not written yet."""
    import time

    from policy.report import merge_reports

    if not paths:
        return None
    deadline = time.monotonic() + wait_s
    for path in paths:
        if not path.exists():
            print(f"training done; waiting for CV report {path}", file=sys.stderr)
            while not path.exists():
                if time.monotonic() > deadline:
                    raise _error("train", f"--cv-json {path}: not written within {wait_s:.0f} s")
                time.sleep(5)
            time.sleep(2)  # let the writer finish the file
    try:
        return merge_reports([json.loads(p.read_text()) for p in paths])
    except (OSError, json.JSONDecodeError, ValueError) as exc:
        raise _error("train", f"--cv-json: {exc}") from None


def _partial_path(path: Path | None) -> Path | None:
    """Where an unfinished run keeps its figures so far: FILE.partial.json next to FILE.json."""
    return None if path is None else path.with_name(f"{path.stem}.partial{path.suffix}")


def run_cv(args: argparse.Namespace) -> int:
    from policy.cv import cross_validate_schemes
    from policy.folds import NUM_FOLDS
    from policy.labels import CLASSIFIERS
    from policy.report import write_reports
    from policy.train import preset_named

    classifiers = args.classifier or list(CLASSIFIERS)
    unknown = [c for c in classifiers if c not in CLASSIFIERS]
    if unknown:
        raise _error("cv", f"unknown classifier {unknown[0]!r}; expected one of {', '.join(CLASSIFIERS)}")
    folds = None
    if args.fold:
        if any(not 1 <= f <= 5 for f in args.fold):
            raise _error("cv", f"--fold must be 1-5, got {args.fold}")
        folds = [f - 1 for f in args.fold]
    schemes = {"both": ["episode", "participant"], "none": []}.get(args.by, [args.by])
    if not schemes and not args.heldout:
        raise _error("cv", "--by none needs --heldout DIR")
    models = sorted(set(args.models or []) | ({"logistic"} if args.baseline else set()))
    for path in (args.json, args.report):
        if path is not None and not path.parent.is_dir():
            raise _error("cv", f"{path}: folder {path.parent} does not exist")
    data = load_data("cv", args.data, args.quiet, labels_from_args(args))
    heldout_data = load_data("cv", args.heldout, args.quiet, labels_from_args(args)) if args.heldout else None
    partial_json, partial_report = _partial_path(args.json), _partial_path(args.report)
    total_fits = len(schemes) * len(classifiers) * (len(folds) if folds else NUM_FOLDS)

    def save_partial(results) -> None:
        done = sum(len(score.fold_accuracies) for r in results for score in r.scores.values())
        try:
            write_reports(
                results,
                partial_json,
                partial_report,
                command_line(),
                partial=f"{done} of {total_fits} fits done",
            )
        except OSError as exc:  # the run itself goes on; only the safety copy is missing
            print(f"handover-console cv: warning: could not write the partial report: {exc}", file=sys.stderr)

    try:
        results = (
            []
            if not schemes
            else cross_validate_schemes(
                data,
                schemes,
                preset_named(args.preset),
                args.seed,
                baseline=args.baseline,
                classifiers=classifiers,
                folds=folds,
                progress=not args.quiet,
                recipe=recipe_from_args(args),
                threads=args.threads,
                stacked={"auto": None, "stacked": True, "separate": False}[args.trainer],
                on_partial=save_partial if args.json or args.report else None,
                models=models,
            )
        )
        heldout = None
        if heldout_data is not None:
            from policy.heldout import heldout_evaluate

            heldout = heldout_evaluate(
                data,
                heldout_data,
                preset_named(args.preset),
                args.seed,
                recipe_from_args(args),
                models,
                classifiers,
                args.threads,
                progress=not args.quiet,
            )
    except ValueError as exc:
        raise _error("cv", str(exc)) from None
    text = _write_cv_reports(args, results, heldout)
    for path in (partial_json, partial_report):
        if path is not None:
            path.unlink(missing_ok=True)
    print(text, end="")
    return 0


def _write_cv_reports(args: argparse.Namespace, results, heldout) -> str:
    """The CV reports (and the held-out section, if any) to --json / --report; returns the Markdown."""
    from policy.heldout import heldout_markdown
    from policy.report import _replace, report_json, report_markdown

    command = command_line()
    recipe = recipe_from_args(args)
    if results:
        report, text = report_json(results), report_markdown(results, command)
    else:
        report = {"preset": args.preset, "seed": args.seed, "features": recipe.as_dict()}
        text = f"### Held-out evaluation, preset `{args.preset}`\n\nCommand: `{command}`\n"
    report["labels"] = labels_from_args(args)
    if heldout is not None:
        report["heldout"] = heldout.as_dict()
        text += "\n" + heldout_markdown(heldout)
    if args.json:
        _replace(args.json, json.dumps(report, indent=2) + "\n")
    if args.report:
        _replace(args.report, text)
    return text


def run_cv_compare(args: argparse.Namespace) -> int:
    from policy.report_compare import CompareError, compare_markdown

    reports = []
    for path in args.reports:
        try:
            reports.append(json.loads(path.read_text()))
        except (OSError, json.JSONDecodeError) as exc:
            raise _error("cv-compare", f"{path}: {exc}") from None
    try:
        table = compare_markdown(reports, args.reference)
    except (CompareError, ValueError) as exc:
        raise _error("cv-compare", str(exc)) from None
    if args.out:
        args.out.write_text(table)
    print(table, end="")
    return 0

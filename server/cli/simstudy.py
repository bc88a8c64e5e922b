"""`handover-console simstudy`: closed-loop simulated study (a thin layer over `server.studies`).

Auto and assist run through the console's own `LiveSession` (`server/studies/console.py`), teleop by the
synthesis teleoperator alone."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "simstudy",
        help="run whole simulated sessions with the policy in the loop and report the study table",
        description="Simulated participants, the simulated Fetch and a policy (auto) or policy + scripted operator "
        "(assist), faster than real time.",
    )
    p.add_argument("--participants", type=int, default=16, metavar="N")
    p.add_argument("--condition", choices=("auto", "assist", "teleop"), default="auto")
    p.add_argument(
        "--model", metavar="BUNDLE_DIR", help="model bundle folder (default: the shipped default bundle)"
    )
    p.add_argument("--minutes", type=float, default=60.0, help="session length (default 60)")
    p.add_argument(
        "--personalise-every",
        type=float,
        default=0.0,
        metavar="MIN",
        help="adapt the OTP classifier online every MIN minutes and hot-swap it into the session (0: off)",
    )
    p.add_argument(
        "--personalise-after-episodes",
        type=int,
        default=0,
        metavar="N",
        help="adapt it after every N-th finished episode instead, on all earlier episodes (0: off)",
    )
    p.add_argument(
        "--personalise-variant",
        metavar="KEY=VALUE,...",
        help="the adaptation's settings (PersonaliseConfig fields, as personalise-eval --variant without "
        "every), e.g. method=prior,prior_half_life=2 (default: PersonaliseConfig's, fine-tune capped at 10 s)",
    )
    p.add_argument(
        "--min-confidence",
        type=float,
        default=None,
        metavar="P",
        help="the proposal confidence floor (setting proposal_min_confidence; default: the bundle's "
        "recommended floor, 0 when it has none; 0: off)",
    )
    p.add_argument(
        "--rearm-p",
        type=float,
        default=0.0,
        metavar="P",
        help="after a reject, no new proposal there until 'go' fell below P (proposal_rearm_p)",
    )
    p.add_argument(
        "--cooldown-growth",
        type=float,
        default=1.0,
        metavar="X",
        help="each further reject before a command multiplies the cooldown by X",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--json", type=Path, metavar="FILE", help="also write per-session results as JSON")
    p.add_argument("--label", help="the run's name in the table (default: from the condition and options)")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=run_simstudy)
    t = subparsers.add_parser(
        "simstudy-table",
        help="one comparison table from several simstudy --json runs",
        description="Prints the study table and the timing/actions table with one row per run, in the order given.",
    )
    t.add_argument("runs", nargs="+", type=Path, metavar="RUN.json")
    t.set_defaults(func=run_simstudy_table)


def _model_path(model: str | None, condition: str) -> Path | None:
    if condition == "teleop":
        return None
    from policy.bundle import BundleError, default_bundle_path, load_bundle

    path = Path(model) if model else default_bundle_path()
    try:
        load_bundle(path)
    except BundleError as exc:
        raise SystemExit(f"handover-console simstudy: error: {exc}") from None
    return path


def _personalise_config(args: argparse.Namespace):
    """The adaptation's settings from --personalise-variant (None: the studies' default); ValueError if bad."""
    if args.personalise_variant is None:
        return None
    if not (args.personalise_every or args.personalise_after_episodes):
        raise ValueError("--personalise-variant needs --personalise-every or --personalise-after-episodes")
    from policy.personalise import config_from_text
    from server.studies.online import default_config

    return config_from_text(args.personalise_variant, default_config())[0]


def _personalised_label(args: argparse.Namespace) -> str:
    if args.personalise_every:
        when = f"{args.personalise_every:g} min"
    elif args.personalise_after_episodes:
        when = (
            f"{args.personalise_after_episodes} episode{'s' if args.personalise_after_episodes > 1 else ''}"
        )
    else:
        return ""
    return f" personalised/{when}" + (f" ({args.personalise_variant})" if args.personalise_variant else "")


def run_simstudy(args: argparse.Namespace) -> int:
    import time

    from server.studies.report import study_markdown, summary_row
    from server.studies.runner import run_study
    from server.studies.session import StudyConfig

    try:
        config = StudyConfig(
            condition=args.condition,
            minutes=args.minutes,
            personalise_every_min=args.personalise_every,
            personalise_after_episodes=args.personalise_after_episodes,
            personalise=_personalise_config(args),
            min_confidence=args.min_confidence,
            rearm_p=args.rearm_p,
            cooldown_growth=args.cooldown_growth,
        )
        model = _model_path(args.model, args.condition)
        started = time.perf_counter()
        results = run_study(
            args.participants, model, config, args.seed, args.workers, progress=not args.quiet
        )
    except ValueError as exc:
        raise SystemExit(f"handover-console simstudy: error: {exc}") from None
    wall_s = time.perf_counter() - started
    label = args.label or f"{args.condition}{_personalised_label(args)}"
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(
            json.dumps(
                {
                    "label": label,
                    "model": str(model) if model else None,
                    "wall_seconds": round(wall_s, 1),
                    "workers": args.workers,
                    "summary": summary_row(results),
                    "sessions": [r.as_dict() for r in results],
                },
                indent=1,
            )
            + "\n"
        )
    print(study_markdown(label, results))
    return 0


def run_simstudy_table(args: argparse.Namespace) -> int:
    from server.studies.report import by_fifth, comparison_markdown

    rows = []
    for path in args.runs:
        try:
            run = json.loads(path.read_text())
            summary = dict(run["summary"])
            if "by_fifth" not in summary:  # a run written before the summary had it
                summary["by_fifth"] = by_fifth([s.get("episode_log", []) for s in run.get("sessions", [])])
            rows.append((str(run["label"]), summary))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise SystemExit(
                f"handover-console simstudy-table: error: {path}: not a simstudy --json file ({exc})"
            ) from None
    print(comparison_markdown(rows))
    return 0

"""`handover-console synth`: write simulated FACT sessions (see robot_bridge/sim/synth.py)."""

from __future__ import annotations

import argparse


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "synth",
        help="synthesise FACT CSV sessions from simulated participants and a scripted teleoperator",
        description="Run the simulator headless with a scripted teleoperator and write one FACT CSV per "
        "participant (quirky header by default) plus a *.truth.json sidecar with the hidden truth.",
    )
    p.add_argument(
        "--participants", type=int, default=20, metavar="N", help="number of sessions (default 20)"
    )
    p.add_argument(
        "--minutes", type=float, default=60.0, metavar="M", help="length of each session (default 60)"
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (created if missing)")
    p.add_argument("--seed", type=int, default=0, metavar="S", help="same seed, same bytes (default 0)")
    p.add_argument(
        "--clean-header", action="store_true", help="write a plain 148-name header instead of the quirky one"
    )
    p.add_argument("--workers", type=int, default=2, metavar="W", help="parallel processes (default 2)")
    p.add_argument(
        "--population",
        default="default",
        metavar="NAME",
        help="who the participants are: default, train, heldout (robot_bridge/sim/population.py) or a "
        ".json file of population settings (default: default)",
    )
    p.set_defaults(func=_run_synth)


def _run_synth(args: argparse.Namespace) -> int:
    from robot_bridge.sim.population import population_named
    from robot_bridge.sim.synth import synthesize

    try:
        population = population_named(args.population)
        paths = synthesize(
            participants=args.participants,
            minutes=args.minutes,
            out_dir=args.out,
            seed=args.seed,
            header="clean" if args.clean_header else "quirky",
            workers=args.workers,
            population=population,
        )
    except ValueError as exc:
        raise SystemExit(f"handover-console synth: error: {exc}") from None
    except OSError as exc:
        raise SystemExit(
            f"handover-console synth: error: cannot write to {args.out!r} ({exc.strerror})"
        ) from None
    print(f"wrote {len(paths)} sessions to {args.out}")
    return 0

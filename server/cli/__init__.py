"""`handover-console`: a thin command line over library functions.

Each topic's subcommands live in a `cli` module next to the code they run (server/cli/<topic>.py,
robot_bridge/cli.py, robot_bridge/sim/cli.py, policy/cli.py, server/report/cli.py); `build_parser`
calls their `register` functions in the order `--help` lists them. Heavy imports (torch, viser, zenoh)
happen inside the subcommand functions, only when the chosen subcommand runs.
"""

from __future__ import annotations

import argparse

import policy.proposal_floor_cli
import robot_bridge.cli
import robot_bridge.sim.cli
import server.report.cli
from server.cli import learning, mcap, records, serve, simstudy


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="handover-console",
        description="Wizard-of-Oz and shared-autonomy console for robot-human handover studies.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    records.register(subparsers)  # import, export
    serve.register(subparsers)  # serve, demo
    records.register_db(subparsers)  # db info
    robot_bridge.cli.register_bridge(subparsers)
    robot_bridge.sim.cli.register(subparsers)  # synth
    learning.register(subparsers)  # train, cv, cv-compare, shadow, personalise, personalise-eval
    policy.proposal_floor_cli.register(subparsers)  # proposal-floor
    simstudy.register(subparsers)  # simstudy, simstudy-table
    server.report.cli.register(subparsers)  # report, export-questionnaires
    mcap.register(subparsers)  # export-mcap
    robot_bridge.cli.register_router(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    # Convention: a subcommand reports a user error (bad file, unknown id) by
    # raising SystemExit("handover-console X: error: ...") - a message, no traceback.
    try:
        result = args.func(args)
    except KeyboardInterrupt:
        return 130
    return int(result or 0)

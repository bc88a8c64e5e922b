"""`handover-console`: a thin command line over library functions.

Each package registers its own subcommands (`register(subparsers)` in a
`commands` module) so this file stays short and heavy imports (torch, viser,
zenoh) happen only when the chosen subcommand runs.
"""

from __future__ import annotations

import argparse
import importlib

# Modules that contribute subcommands; each has `register(subparsers)`.
COMMAND_MODULES = (
    "server.commands",
    "robot_bridge.commands",
    "robot_bridge.sim.commands",
    "policy.commands",
    "server.learning_commands",  # after policy.commands: extends its `train`
    "server.simstudy_commands",
    "server.report.commands",
    "server.mcap_commands",
    "robot_bridge.router",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="handover-console",
        description="Wizard-of-Oz and shared-autonomy console for robot-human handover studies.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for module_name in COMMAND_MODULES:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue  # package without commands yet
        module.register(subparsers)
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


if __name__ == "__main__":
    raise SystemExit(main())

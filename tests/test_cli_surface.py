"""The command line's surface: every subcommand and its options, as they were before the CLI modules moved
to `cli.py` names (issue 15). A new option is added here in the same commit that adds it."""

from __future__ import annotations

import argparse
import subprocess
import sys

from server.cli import build_parser

# Subcommands in `--help` order -> their options and positionals (dest), taken before the move.
SURFACE = {
    "import": ["--allow-duplicate", "--db", "--participant", "--ros-config", "files"],
    "export": ["--clean-header", "--corrections", "--db", "--out", "session"],
    "serve": [
        "--config",
        "--db",
        "--host",
        "--model",
        "--new-tokens",
        "--no-scene",
        "--port",
        "--zenoh-connect",
        "--zenoh-listen",
    ],
    "demo": [
        "--backend",
        "--config",
        "--db",
        "--host",
        "--model",
        "--no-open",
        "--no-scene",
        "--port",
        "--robot",
        "--ros-config",
        "--secure",
        "--zenoh-connect",
        "--zenoh-listen",
    ],
    "db info": ["--db"],
    "bridge": [
        "--autoplay",
        "--backend",
        "--connect",
        "--file",
        "--heartbeat-timeout",
        "--listen",
        "--log-level",
        "--participant",
        "--pose-dtype",
        "--rate",
        "--robot",
        "--ros-config",
        "--seed",
        "--speed",
        "--zenoh-config",
    ],
    "synth": [
        "--clean-header",
        "--minutes",
        "--out",
        "--participants",
        "--population",
        "--seed",
        "--workers",
    ],
    "train": [
        "--augment,--no-augment",
        "--base",
        "--context",
        "--cv-json",
        "--db",
        "--features",
        "--from-db",
        "--keep-bad",
        "--labels",
        "--model-kind",
        "--otp-oversampling",
        "--out",
        "--parent",
        "--preset",
        "--quiet",
        "--seed",
        "--sessions",
        "--threads",
        "data",
    ],
    "cv": [
        "--augment,--no-augment",
        "--baseline",
        "--by",
        "--classifier",
        "--features",
        "--fold",
        "--heldout",
        "--json",
        "--labels",
        "--model-kind",
        "--models",
        "--no-otp-oversampling",
        "--otp-oversampling",
        "--preset",
        "--quiet",
        "--report",
        "--seed",
        "--threads",
        "--trainer",
        "data",
    ],
    "cv-compare": ["--out", "--reference", "reports"],
    "shadow": ["--db", "--files", "--json", "--plot", "--sessions", "--tolerance", "model"],
    "personalise": [
        "--base",
        "--before-episode",
        "--db",
        "--files",
        "--max-seconds",
        "--method",
        "--out",
        "--participant",
    ],
    "personalise-eval": [
        "--every-episodes",
        "--folds",
        "--json",
        "--max-epochs",
        "--max-seconds",
        "--method",
        "--plot",
        "--preset",
        "--quiet",
        "--replot",
        "--schedule",
        "--seed",
        "--threads",
        "--variant",
        "data",
    ],
    "proposal-floor": ["--out", "--quiet", "bundle", "data"],
    "simstudy": [
        "--condition",
        "--cooldown-growth",
        "--json",
        "--label",
        "--min-confidence",
        "--minutes",
        "--model",
        "--participants",
        "--personalise-after-episodes",
        "--personalise-every",
        "--personalise-variant",
        "--quiet",
        "--rearm-p",
        "--seed",
        "--workers",
    ],
    "simstudy-table": ["runs"],
    "report": ["--db", "--model", "--out", "--seed", "sessions"],
    "export-questionnaires": ["--db", "--out", "sessions"],
    "export-mcap": ["--db", "--out", "session"],
    "router": ["--config", "--listen"],
}


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    found = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]  # no public accessor
    return found[0].choices if found else {}


def _options(parser: argparse.ArgumentParser) -> list[str]:
    skip = (argparse._HelpAction, argparse._SubParsersAction)
    return sorted(",".join(a.option_strings) or a.dest for a in parser._actions if not isinstance(a, skip))


def _surface() -> dict[str, list[str]]:
    surface = {}
    for name, parser in _subcommands(build_parser()).items():
        nested = _subcommands(parser)  # `db info`
        surface.update(
            {f"{name} {sub}": _options(p) for sub, p in nested.items()} or {name: _options(parser)}
        )
    return surface


def test_every_subcommand_keeps_its_options_and_its_place_in_the_help():
    surface = _surface()
    assert list(surface) == list(SURFACE)
    for command, options in SURFACE.items():
        assert surface[command] == options, command


def test_python_dash_m_runs_the_same_command_line():
    done = subprocess.run(
        [sys.executable, "-m", "server.cli", "db", "info", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert done.returncode == 0 and done.stdout.startswith("usage: handover-console db info"), done.stderr

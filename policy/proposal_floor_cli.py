"""`handover-console proposal-floor BUNDLE DATA... --out NEW`: record a bundle's recommended proposal floor.

The floor is computed by policy.proposal_floor's rule on the bundle's own training sessions (DATA must be
them: their fingerprint is checked against the manifest) and written into a new bundle (same weights file,
new version id, parent = the old one). `train` records it for the bundles it makes (`record_floor`).
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

from policy.cli import _error


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "proposal-floor",
        help="compute a bundle's recommended proposal floor on its training sessions into a new bundle",
    )
    p.add_argument("bundle", type=Path, metavar="BUNDLE", help="the model bundle folder")
    p.add_argument("data", nargs="+", metavar="DATA", help="its training FACT CSV files or folders of them")
    p.add_argument("--out", required=True, type=Path, metavar="MODEL_DIR", help="new bundle folder")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=run_proposal_floor)


def _sessions(command: str, data: list[str], quiet: bool):
    from tqdm import tqdm

    from policy.dataset import resolve_data_paths
    from policy.fact_csv import FactFormatError, read_fact_csv

    try:
        files = resolve_data_paths(data)
        return [read_fact_csv(f) for f in tqdm(files, desc="reading FACT files", unit="file", disable=quiet)]
    except (FactFormatError, OSError, ValueError) as exc:
        raise _error(command, str(exc)) from None


def _check_training_data(command: str, bundle, sessions) -> None:
    from policy.dataset import combined_fingerprint, session_fingerprint

    recorded = bundle.manifest.training_data.get("fingerprint")
    given = combined_fingerprint([session_fingerprint(s) for s in sessions])
    if recorded is not None and given != recorded:
        raise _error(
            command,
            f"DATA is not {bundle.version}'s training data (fingerprint {given}, the manifest says {recorded}): "
            "the floor is computed on the sessions the bundle was trained on",
        )


def record_floor(command: str, bundle, sessions, out: Path, quiet: bool = True, keep_parent: bool = False):
    """`bundle` with the rule's floor on `sessions`, written to `out` (a BundleError becomes the error)."""
    from policy.bundle import BundleError
    from policy.proposal_floor import recommended_floor, with_proposal_floor

    try:
        floor = recommended_floor(bundle, sessions, progress=not quiet)
        return with_proposal_floor(bundle, floor, out, keep_parent)
    except (BundleError, ValueError) as exc:
        raise _error(command, str(exc)) from None


def _summary(bundle) -> str:
    floors = bundle.manifest.proposal_floor["classifiers"]
    return ", ".join(f"{name} {entry['floor']:.2f}" for name, entry in floors.items())


def run_proposal_floor(args: argparse.Namespace) -> int:
    from policy.bundle import BundleError, load_bundle

    try:
        bundle = load_bundle(args.bundle)
    except BundleError as exc:
        raise _error("proposal-floor", str(exc)) from None
    if args.out.exists() and any(args.out.iterdir()):
        raise _error("proposal-floor", f"{args.out} already exists and is not empty (bundles are immutable)")
    sessions = _sessions("proposal-floor", args.data, args.quiet)
    _check_training_data("proposal-floor", bundle, sessions)
    new = record_floor("proposal-floor", bundle, sessions, args.out, args.quiet)
    print(f"wrote model bundle {new.version} (from {bundle.version}) to {args.out}: floor {_summary(new)}")
    return 0


def train_with_floor(args: argparse.Namespace, train) -> object:
    """`train`: `train(folder)` writes the bundle into a scratch folder beside --out; the floor on the same
    DATA makes the bundle in --out (the manifest keeps train's parent)."""
    scratch = args.out.with_name(f".{args.out.name}.unfloored")
    shutil.rmtree(scratch, ignore_errors=True)
    try:
        trained = train(scratch)
        sessions = _sessions("train", args.data, True)
        bundle = record_floor("train", trained, sessions, args.out, args.quiet, keep_parent=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    print(f"proposal floor: {_summary(bundle)}")
    return bundle

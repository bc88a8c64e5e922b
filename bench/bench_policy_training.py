"""Training time of the 5-fold participant CV, all four classifiers, for a preset.

    .venv/bin/python bench/bench_policy_training.py DATA... --preset fast
    .venv/bin/python bench/bench_policy_training.py DATA... --preset paper --folds 1 --max-epochs 2

DATA are FACT files or folders (e.g. `handover-console synth --out /tmp/hc_data/synth20`).
With `--folds N` only the first N folds run and the full CV time is extrapolated (x 5 / N);
with `--max-epochs E` each fit is capped at E epochs and the time per epoch is reported with
the full-CV time for 21 epochs (the fewest early stopping allows with patience 20) and 100
epochs (the cap) for the paper preset. Extrapolated figures are named `..._extrapolated`.
"""

from __future__ import annotations

import argparse
import dataclasses
import time

from policy.cv import cross_validate
from policy.dataset import PolicyData
from policy.folds import NUM_FOLDS
from policy.labels import CLASSIFIERS
from policy.train import preset_named


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", nargs="+")
    parser.add_argument("--preset", choices=("fast", "paper"), default="fast")
    parser.add_argument("--folds", type=int, default=NUM_FOLDS, help="run only the first N folds and extrapolate")
    parser.add_argument("--max-epochs", type=int, help="cap the epochs of every fit and extrapolate per epoch")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--classifier", action="append", choices=CLASSIFIERS, help="only these (default: all four)")
    args = parser.parse_args()
    preset = preset_named(args.preset)
    if args.max_epochs:
        preset = dataclasses.replace(preset, max_epochs=args.max_epochs)
    data = PolicyData.load(args.data, progress=False)
    started = time.perf_counter()
    classifiers = args.classifier or list(CLASSIFIERS)
    result = cross_validate(
        data, "participant", preset, folds=range(args.folds), threads=args.threads, classifiers=classifiers, progress=True
    )
    wall = time.perf_counter() - started
    scale = NUM_FOLDS / args.folds
    name = f"policy_cv_participant_{args.preset}"
    print(f"# {len(data.names)} sessions, fingerprint {data.fingerprint}, {args.folds} fold(s) run, {args.threads} thread(s)")
    for classifier in classifiers:
        score = result.scores[classifier]
        seconds, epochs = sum(score.fold_seconds), sum(score.fold_epochs)
        print(f"BENCH {name}_{classifier}_train_seconds_per_fold {seconds / args.folds:.1f} s")
        print(f"BENCH {name}_{classifier}_seconds_per_epoch {seconds / max(epochs, 1):.2f} s")
        print(f"# {classifier}: epochs per fold {score.fold_epochs}, accuracy {score.fold_accuracies}")
    per_epoch = sum(sum(s.fold_seconds) / max(sum(s.fold_epochs), 1) for s in result.scores.values())
    suffix = "" if args.folds == NUM_FOLDS and not args.max_epochs else "_extrapolated"
    if len(classifiers) < len(CLASSIFIERS):
        suffix += "_" + "_".join(classifiers)
    if args.max_epochs:
        for epochs in (21, preset_named(args.preset).max_epochs):
            print(f"BENCH {name}_full_cv_{epochs}_epochs_seconds{suffix} {per_epoch * epochs * NUM_FOLDS:.0f} s")
    else:
        print(f"BENCH {name}_full_cv_wall_seconds{suffix} {wall * scale:.0f} s")


if __name__ == "__main__":
    main()

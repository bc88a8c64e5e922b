"""Temporal context beside the 0.5 s window: participant CV (or a held-out population) of the CNN, the
logistic baseline, gradient boosting and the served ensemble, and per context rule (policy.temporal)
the logistic and boosting members with that rule's context and the ensemble of the CNN with them (what
`train --context RULE` serves). Prints one `ACC` line per classifier and model (with the per-fold
figures) and one `FOLD` line per fold.

    .venv/bin/python bench/bench_temporal_context.py TRAIN_DIR [--heldout DIR] [--context RULE ...]
        [--classifier NAME ...] [--labels published|exchange] [--seed 0]

Windows are made as the `fast` preset's default recipe makes them (body-v1, augmentation of training
windows, no OTP over-sampling), a window's augmentation drawn once for its whole history (the longest
rule's; a shorter rule reads the tail of it) so the context moves with it, as `train --context` does
(policy.temporal.context_arrays). Every model is scored from the arrays a bundle would hold, through the
serving code (policy.ensemble.NumpyEnsemble), on the same windows. Without `--heldout`: 5-fold
participant CV on TRAIN_DIR (the folds `cv --by participant` uses); with it: trained on all of
TRAIN_DIR, tested on every session of DIR.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from policy.comparison import fit_members
from policy.cv import fold_split
from policy.dataset import PolicyData
from policy.ensemble import NumpyEnsemble, NumpyForest, NumpyLogistic, split_member_arrays
from policy.features import DEFAULT_RECIPE, apply_rule, augment_windows
from policy.folds import NUM_FOLDS
from policy.labels import (
    CLASSIFIERS,
    EXCHANGE_LABELS,
    LABEL_RULES,
    WINDOW_STEPS,
    SampleSet,
    balance,
    classes_of,
)
from policy.network_numpy import NumpyHandoverCNN
from policy.temporal import CONTEXT_RULES, context_rule, context_vector, history_windows
from policy.train import preset_named, set_torch_threads, train_classifier


def make(data: PolicyData, classifier: str, samples, rng, training: bool, rules: list[str]):
    """Windows, {rule: context vectors}, labels of the samples a run scores (`scored`)."""
    return make_from(data, scored(classifier, samples, rng), rng, training, rules)


def scored(classifier: str, samples: SampleSet, rng) -> SampleSet:
    """The samples a run trains or tests on: a timing classifier's balanced (`balance`), OTP's all."""
    return samples if classifier == "otp" else balance(samples, rng)


def make_from(data: PolicyData, samples: SampleSet, rng, training: bool, rules: list[str]):
    """Windows, {rule: context vectors}, labels: the histories of the longest rule, augmented once."""
    steps = max([WINDOW_STEPS] + [context_rule(r).steps for r in rules])
    history = history_windows(data.poses, samples.session, samples.row, steps)
    if training and DEFAULT_RECIPE.augment:
        history = augment_windows(history, rng)
    window = apply_rule(history[:, -WINDOW_STEPS:], DEFAULT_RECIPE.rule)
    contexts = {
        r: context_vector(history[:, -context_rule(r).steps :], DEFAULT_RECIPE.rule, r) for r in rules
    }
    return window, contexts, samples.label.astype(np.int64)


def _ensemble(cnn: NumpyHandoverCNN, members: dict, width: int) -> NumpyEnsemble:
    _, logistic, forest = split_member_arrays(members)
    return NumpyEnsemble(cnn, NumpyLogistic(**logistic), NumpyForest.from_arrays(forest), width)


def fit_all(train, test, num_classes: int, seed: int, rules: list[str]) -> dict[str, np.ndarray]:
    (xw, xc, y), (tw, tc) = train, test
    result = train_classifier(xw, y, num_classes, preset_named("fast"), seed=seed)
    cnn = NumpyHandoverCNN(result.model.weights(), result.mean, result.std, WINDOW_STEPS)
    plain = _ensemble(cnn, fit_members(xw, y, num_classes, seed), 0).member_probabilities(tw)
    probs = dict(plain)
    probs["ensemble"] = sum(plain.values()) / 3
    for rule in rules:
        members = fit_members(xw, y, num_classes, seed, context=xc[rule])
        parts = _ensemble(cnn, members, context_rule(rule).width).member_probabilities(tw, tc[rule])
        probs[f"logistic+{rule}"], probs[f"hgb+{rule}"] = parts["logistic"], parts["hgb"]
        probs[f"ensemble+{rule}"] = sum(parts.values()) / 3
    return probs


def splits(train: PolicyData, held: PolicyData | None, classifier: str, index: int, seed: int) -> list:
    """(rng, training samples, test samples, test data, fit seed) per fold: the 5 folds of participant
    CV on `train`, or with `held` one split, all of `train` against all of `held` (`index`: the
    classifier's place in the run, which seeds that fit)."""
    if held is None:
        out = []
        for fold in range(NUM_FOLDS):
            train_s, test_s = fold_split(train, classifier, "participant", fold)
            rng = np.random.default_rng([seed, fold, CLASSIFIERS.index(classifier)])
            out.append((rng, train_s, test_s, train, seed + fold))
        return out
    rng = np.random.default_rng([seed, 55, CLASSIFIERS.index(classifier)])
    return [(rng, train.samples[classifier], held.samples[classifier], held, seed + index)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("train", help="folder of FACT files (participant CV, or the training population)")
    parser.add_argument("--heldout", help="folder of FACT files of another population to test on")
    parser.add_argument("--context", action="append", choices=tuple(CONTEXT_RULES), help="default: all")
    parser.add_argument("--classifier", action="append", choices=CLASSIFIERS)
    parser.add_argument("--labels", choices=LABEL_RULES, default=EXCHANGE_LABELS)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    rules = args.context or list(CONTEXT_RULES)
    set_torch_threads(1)
    started = time.perf_counter()
    train = PolicyData.load([args.train], progress=False, labels=args.labels)
    held = PolicyData.load([args.heldout], progress=False, labels=args.labels) if args.heldout else None
    where = "held-out" if held else "participant CV"
    print(f"# {where}, train {train.fingerprint}, context rules {', '.join(rules)}, labels {args.labels}")
    for index, classifier in enumerate(args.classifier or CLASSIFIERS):
        num_classes = len(classes_of(classifier))
        accuracy: dict[str, list[float]] = {}
        for fold, (rng, train_s, test_s, test_data, seed) in enumerate(
            splits(train, held, classifier, index, args.seed)
        ):
            fit = make(train, classifier, train_s, rng, True, rules)
            tw, tc, ty = make(test_data, classifier, test_s, rng, False, rules)
            for name, p in fit_all(fit, (tw, tc), num_classes, seed, rules).items():
                accuracy.setdefault(name, []).append(float(np.mean(p.argmax(axis=1) == ty)))
            done = " ".join(f"{n}={100 * v[-1]:.1f}" for n, v in accuracy.items())
            print(f"FOLD {classifier} {fold + 1} {time.perf_counter() - started:.0f}s {done}", flush=True)
        for name, values in accuracy.items():
            folds = " ".join(f"{100 * v:.1f}" for v in values)
            print(f"ACC {where} {classifier} {name} {100 * np.mean(values):.1f} [{folds}]", flush=True)
    print(f"# {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()

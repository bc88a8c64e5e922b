"""Temporal context beside the 0.5 s window: participant CV (or a held-out population) of the CNN, the
logistic baseline and gradient boosting, each without and with 3 s summary features
(policy.temporal), and small ensembles of them. Prints one `ACC` line per classifier and model.

    .venv/bin/python bench/bench_temporal_context.py TRAIN_DIR [--heldout DIR] [--steps 30]
        [--classifier NAME ...] [--labels published|exchange] [--seed 0]

Windows are made as the `fast` preset's default recipe makes them (body-v1, augmentation of training
windows, no OTP over-sampling), except that a window's augmentation is drawn once for its whole
history so the context moves with it. The CNN sees the window only (its input layer is the
published one); the context feeds the logistic (`logistic_ctx`) and boosting (`hgb_ctx`) models.
Without `--heldout`: 5-fold participant CV on TRAIN_DIR (the folds `cv --by participant` uses);
with it: trained on all of TRAIN_DIR, tested on every session of DIR.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from policy.baseline import LogisticBaseline
from policy.comparison import Boosting
from policy.cv import fold_split
from policy.dataset import PolicyData
from policy.features import DEFAULT_RECIPE, apply_rule, augment_windows
from policy.folds import NUM_FOLDS
from policy.labels import CLASSIFIERS, EXCHANGE_LABELS, LABEL_RULES, WINDOW_STEPS, balance, classes_of
from policy.temporal import CONTEXT_STEPS, context_features, history_windows
from policy.train import preset_named, set_torch_threads, train_classifier

ENSEMBLES = {
    "ens(cnn,logistic,hgb)": ("cnn", "logistic", "hgb"),
    "ens(cnn,hgb)": ("cnn", "hgb"),
    "ens(cnn,logistic)": ("cnn", "logistic"),
    "ens(cnn,logistic_ctx,hgb_ctx)": ("cnn", "logistic_ctx", "hgb_ctx"),
    "ens(cnn,hgb_ctx)": ("cnn", "hgb_ctx"),
}


def make(data: PolicyData, classifier: str, samples, rng, training: bool, steps: int):
    if classifier != "otp":
        samples = balance(samples, rng)
    history = history_windows(data.poses, samples.session, samples.row, steps)
    if training and DEFAULT_RECIPE.augment:
        history = augment_windows(history, rng)
    window = apply_rule(history[:, -WINDOW_STEPS:], DEFAULT_RECIPE.rule)
    return window, context_features(history, DEFAULT_RECIPE.rule), samples.label.astype(np.int64)


def fit_all(train, test, num_classes: int, seed: int) -> dict[str, np.ndarray]:
    (xw, xc, y), (tw, tc) = train, test
    probs = {"cnn": train_classifier(xw, y, num_classes, preset_named("fast"), seed=seed).probabilities(tw)}

    def flat(w, c):
        return np.concatenate([w.reshape(len(w), -1), c], axis=1)[:, None, :]

    probs["logistic"] = LogisticBaseline.fit(xw, y, num_classes).probabilities(tw)
    probs["logistic_ctx"] = LogisticBaseline.fit(flat(xw, xc), y, num_classes).probabilities(flat(tw, tc))
    probs["hgb"] = Boosting.fit(xw, y, seed).probabilities(tw, num_classes)
    probs["hgb_ctx"] = Boosting.fit(xw, y, seed, extra=xc).probabilities(tw, num_classes, extra=tc)
    for name, members in ENSEMBLES.items():
        probs[name] = sum(probs[m] for m in members) / len(members)
    return probs


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("train", help="folder of FACT files (participant CV, or the training population)")
    parser.add_argument("--heldout", help="folder of FACT files of another population to test on")
    parser.add_argument("--steps", type=int, default=CONTEXT_STEPS, help="history length in 0.1 s steps")
    parser.add_argument("--classifier", action="append", choices=CLASSIFIERS)
    parser.add_argument("--labels", choices=LABEL_RULES, default=EXCHANGE_LABELS)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    set_torch_threads(1)
    started = time.perf_counter()
    train = PolicyData.load([args.train], progress=False, labels=args.labels)
    held = PolicyData.load([args.heldout], progress=False, labels=args.labels) if args.heldout else None
    where = "held-out" if held else "participant CV"
    print(f"# {where}, train {train.fingerprint}, {args.steps}-step history, labels {args.labels}")
    for index, classifier in enumerate(args.classifier or CLASSIFIERS):
        num_classes = len(classes_of(classifier))
        accuracy: dict[str, list[float]] = {}
        if held is None:
            for fold in range(NUM_FOLDS):
                train_s, test_s = fold_split(train, classifier, "participant", fold)
                rng = np.random.default_rng([args.seed, fold, CLASSIFIERS.index(classifier)])
                fit = make(train, classifier, train_s, rng, True, args.steps)
                tw, tc, ty = make(train, classifier, test_s, rng, False, args.steps)
                for name, p in fit_all(fit, (tw, tc), num_classes, args.seed + fold).items():
                    accuracy.setdefault(name, []).append(float(np.mean(p.argmax(axis=1) == ty)))
        else:
            rng = np.random.default_rng([args.seed, 55, CLASSIFIERS.index(classifier)])
            fit = make(train, classifier, train.samples[classifier], rng, True, args.steps)
            tw, tc, ty = make(held, classifier, held.samples[classifier], rng, False, args.steps)
            for name, p in fit_all(fit, (tw, tc), num_classes, args.seed + index).items():
                accuracy[name] = [float(np.mean(p.argmax(axis=1) == ty))]
        for name, values in accuracy.items():
            print(f"ACC {where} {classifier} {name} {100 * np.mean(values):.1f}", flush=True)
    print(f"# {time.perf_counter() - started:.0f} s")


if __name__ == "__main__":
    main()

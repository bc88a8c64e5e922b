"""Held-out population: train on all of one population's sessions, score on another's (`cv --heldout`).

Every classifier is trained once on all training sessions (the recipe's balancing, augmentation and
over-sampling, as `train` does), and tested on every session of the held-out data (timing sets
balanced by down-sampling, OTP as it is), beside the other models asked for (policy.comparison).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from tqdm import tqdm

from policy.comparison import check_models, compare_models
from policy.dataset import PolicyData
from policy.features import PUBLISHED_RECIPE, FeatureRecipe
from policy.labels import CLASSIFIERS, classes_of
from policy.train import TrainPreset, set_torch_threads, train_classifier


@dataclass
class HeldoutResult:
    train_fingerprint: str
    test_fingerprint: str
    test_sessions: list[str]
    accuracy: dict[str, dict[str, float]] = field(default_factory=dict)  # classifier: {model: accuracy}
    test_sizes: dict[str, int] = field(default_factory=dict)
    otp_per_session: dict[str, dict[str, float]] = field(default_factory=dict)  # model: {session: accuracy}
    seconds: float = 0.0

    def as_dict(self) -> dict:
        return {
            "train_fingerprint": self.train_fingerprint,
            "data_fingerprint": self.test_fingerprint,
            "sessions": self.test_sessions,
            "accuracy": self.accuracy,
            "test_sizes": self.test_sizes,
            "otp_per_session": self.otp_per_session,
            "seconds": self.seconds,
        }


def heldout_evaluate(
    train: PolicyData,
    test: PolicyData,
    preset: TrainPreset,
    seed: int = 0,
    recipe: FeatureRecipe = PUBLISHED_RECIPE,
    models: Sequence[str] = ("logistic",),
    classifiers: Sequence[str] = CLASSIFIERS,
    threads: int | None = None,
    progress: bool = True,
) -> HeldoutResult:
    if not train.names or not test.names:
        raise ValueError("held-out evaluation needs training and held-out sessions")
    models = check_models(models)
    set_torch_threads(threads)
    started = time.perf_counter()
    result = HeldoutResult(train.fingerprint, test.fingerprint, list(test.names))
    for classifier in tqdm(
        classifiers, desc=f"held-out ({preset.name})", unit="classifier", disable=not progress
    ):
        index = CLASSIFIERS.index(classifier)
        rng = np.random.default_rng([seed, 55, index])
        num_classes = len(classes_of(classifier))
        x_train, y_train = train.arrays(
            classifier, train.samples[classifier], rng, training=True, recipe=recipe
        )
        x_test, y_test = test.arrays(classifier, test.samples[classifier], rng, training=False, recipe=recipe)
        trained = train_classifier(x_train, y_train, num_classes, preset, seed=seed + index)
        cnn_probs = trained.probabilities(x_test)
        predicted = {"cnn": cnn_probs.argmax(axis=1)}
        predicted |= compare_models(
            models, x_train, y_train, x_test, num_classes, cnn_probs, seed + index, threads
        )
        result.accuracy[classifier] = {m: float(np.mean(p == y_test)) for m, p in predicted.items()}
        result.test_sizes[classifier] = len(y_test)
        if classifier == "otp":  # not resampled: windows line up with the samples
            sessions = test.samples["otp"].session
            for m, p in predicted.items():
                result.otp_per_session[m] = {
                    test.names[s]: float(np.mean(p[sessions == s] == y_test[sessions == s]))
                    for s in np.unique(sessions)
                }
    result.seconds = time.perf_counter() - started
    return result


def heldout_markdown(result: HeldoutResult) -> str:
    models = list(next(iter(result.accuracy.values())).keys()) if result.accuracy else []
    header = ["classifier", *(("CNN" if m == "cnn" else m) for m in models), "test windows"]
    lines = [
        f"### Held-out population: {len(result.test_sessions)} sessions, fingerprint `{result.test_fingerprint}`",
        "",
        f"Trained on all sessions of `{result.train_fingerprint}`. Accuracy (%):",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for classifier, accuracy in result.accuracy.items():
        cells = [f"{100 * accuracy[m]:.1f}" for m in models]
        lines.append(f"| `{classifier}` | " + " | ".join(cells) + f" | {result.test_sizes[classifier]} |")
    for m, per_session in result.otp_per_session.items():
        values = [100 * v for v in per_session.values()]
        if values:
            lines.append(
                f"\nOTP per held-out session, {'CNN' if m == 'cnn' else m}: "
                f"{min(values):.1f}-{max(values):.1f} % (median {np.median(values):.1f})"
            )
    lines += ["", f"Wall time: {result.seconds:.0f} s."]
    return "\n".join(lines) + "\n"

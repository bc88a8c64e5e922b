"""5-fold cross-validation of the four classifiers, by participant or by episode.

For each classifier and fold: training samples are the other folds' (timing
sets balanced, OTP over-sampled), test samples are the fold's own (timing sets
balanced by down-sampling, OTP left as it is). Nothing derived from a test
fold (normalisation, Gaussian draws, mirror images) reaches training.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Sequence

import numpy as np
from tqdm import tqdm

from policy.baseline import LogisticBaseline
from policy.dataset import PolicyData
from policy.folds import NUM_FOLDS, Scheme, episode_fifth, fold_of
from policy.labels import CLASSIFIERS, SampleSet, classes_of
from policy.train import TrainPreset, train_classifier, use_all_cores


@dataclass
class ClassifierScore:
    fold_accuracies: list[float] = field(default_factory=list)
    fold_test_sizes: list[int] = field(default_factory=list)
    fold_epochs: list[int] = field(default_factory=list)
    fold_seconds: list[float] = field(default_factory=list)
    baseline_fold_accuracies: list[float] = field(default_factory=list)

    @property
    def mean_accuracy(self) -> float:
        return float(np.mean(self.fold_accuracies)) if self.fold_accuracies else float("nan")

    @property
    def baseline_mean_accuracy(self) -> float | None:
        return float(np.mean(self.baseline_fold_accuracies)) if self.baseline_fold_accuracies else None


@dataclass
class CvResult:
    scheme: Scheme
    preset: TrainPreset
    seed: int
    data_fingerprint: str
    sessions: list[str]
    folds_run: list[int]
    scores: dict[str, ClassifierScore]
    otp_fifth_correct: list[int]
    otp_fifth_total: list[int]
    otp_oversampling: bool = True
    seconds: float = 0.0

    @property
    def otp_by_episode_fifth(self) -> list[float | None]:
        return [c / t if t else None for c, t in zip(self.otp_fifth_correct, self.otp_fifth_total)]


def _accuracy(predicted: np.ndarray, labels: np.ndarray) -> float:
    return float(np.mean(predicted == labels)) if len(labels) else float("nan")


def cross_validate(
    data: PolicyData,
    scheme: Scheme | str,
    preset: TrainPreset,
    seed: int = 0,
    baseline: bool = False,
    classifiers: Sequence[str] = CLASSIFIERS,
    folds: Sequence[int] | None = None,
    progress: bool = True,
    otp_oversampling: bool = True,
    threads: int | None = None,
) -> CvResult:
    """Run the CV; `folds` restricts which folds are tested (e.g. one fold for a timing estimate)."""
    scheme = Scheme(scheme)
    folds_run = list(range(NUM_FOLDS)) if folds is None else sorted(set(folds))
    use_all_cores(threads)
    started = time.perf_counter()
    result = CvResult(
        scheme, preset, seed, data.fingerprint, list(data.names), folds_run,
        {c: ClassifierScore() for c in classifiers}, [0] * NUM_FOLDS, [0] * NUM_FOLDS, otp_oversampling,
    )
    jobs = [(c, f) for c in classifiers for f in folds_run]
    bar = tqdm(jobs, desc=f"CV by {scheme.value} ({preset.name})", unit="fold", disable=not progress)
    for classifier, fold in bar:
        bar.set_postfix_str(f"{classifier} fold {fold + 1}")
        _run_fold(data, scheme, classifier, fold, preset, seed, baseline, otp_oversampling, result)
    result.seconds = time.perf_counter() - started
    return result


def fold_split(data: PolicyData, classifier: str, scheme: Scheme | str, fold: int) -> tuple[SampleSet, SampleSet]:
    """Training and test samples of one fold (before balancing and over-sampling)."""
    samples = data.samples[classifier]
    fold_ids = fold_of(samples, scheme, data.session_episodes)
    return samples.take(np.flatnonzero(fold_ids != fold)), samples.take(np.flatnonzero(fold_ids == fold))


def _run_fold(
    data: PolicyData, scheme: Scheme, classifier: str, fold: int, preset: TrainPreset,
    seed: int, baseline: bool, otp_oversampling: bool, result: CvResult,
) -> None:
    train, test = fold_split(data, classifier, scheme, fold)
    rng = np.random.default_rng([seed, fold, CLASSIFIERS.index(classifier)])
    num_classes = len(classes_of(classifier))
    x_train, y_train = data.arrays(classifier, train, rng, training=True, oversample=otp_oversampling)
    x_test, y_test = data.arrays(classifier, test, rng, training=False)
    trained = train_classifier(x_train, y_train, num_classes, preset, seed=seed + fold)
    predicted = trained.predict(x_test) if len(x_test) else np.zeros(0, np.int64)
    score = result.scores[classifier]
    score.fold_accuracies.append(_accuracy(predicted, y_test))
    score.fold_test_sizes.append(len(y_test))
    score.fold_epochs.append(trained.epochs)
    score.fold_seconds.append(trained.seconds)
    if baseline:
        fitted = LogisticBaseline.fit(x_train, y_train, num_classes)
        score.baseline_fold_accuracies.append(_accuracy(fitted.predict(x_test), y_test) if len(x_test) else float("nan"))
    if classifier == "otp" and len(y_test):
        # OTP test sets are not resampled, so the windows line up with the test samples.
        fifth = episode_fifth(test, data.session_episodes)
        for n in range(NUM_FOLDS):
            at = fifth == n
            result.otp_fifth_correct[n] += int(np.sum(predicted[at] == y_test[at]))
            result.otp_fifth_total[n] += int(np.sum(at))

"""5-fold cross-validation of the four classifiers, by participant or by episode.

For each classifier and fold: training samples are the other folds' (timing
sets balanced, OTP over-sampled), test samples are the fold's own (timing sets
balanced by down-sampling, OTP left as it is). Nothing derived from a test
fold (normalisation, Gaussian draws, mirror images) reaches training.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from tqdm import tqdm

from policy.comparison import check_models, compare_models
from policy.dataset import PolicyData
from policy.features import PUBLISHED_RECIPE, FeatureRecipe
from policy.folds import NUM_FOLDS, Scheme, episode_fifth, fold_of
from policy.labels import CLASSIFIERS, SampleSet, classes_of
from policy.stacked import StackJob, cv_prefers_stacking, train_stacked
from policy.train import TrainedClassifier, TrainPreset, set_torch_threads, train_classifier


@dataclass
class ClassifierScore:
    folds: list[int] = field(default_factory=list)  # 0-based, in the order of the lists below
    fold_accuracies: list[float] = field(default_factory=list)
    fold_test_sizes: list[int] = field(default_factory=list)
    fold_epochs: list[int] = field(default_factory=list)
    fold_seconds: list[float] = field(default_factory=list)
    baseline_fold_accuracies: list[float] = field(default_factory=list)
    model_fold_accuracies: dict[str, list[float]] = field(
        default_factory=dict
    )  # hgb, ensemble (policy.comparison)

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
    recipe: FeatureRecipe = PUBLISHED_RECIPE
    seconds: float = 0.0

    @property
    def otp_oversampling(self) -> bool:
        """The published over-sampling (as the reports' `otp_oversampling` switch always meant)."""
        return self.recipe.otp_oversampling == "published"

    @property
    def otp_by_episode_fifth(self) -> list[float | None]:
        return [c / t if t else None for c, t in zip(self.otp_fifth_correct, self.otp_fifth_total)]


def _accuracy(predicted: np.ndarray, labels: np.ndarray) -> float:
    return float(np.mean(predicted == labels)) if len(labels) else float("nan")


def cross_validate(
    data: PolicyData, scheme: Scheme | str, preset: TrainPreset, seed: int = 0, **options
) -> CvResult:
    """The CV of one scheme; `options` are `cross_validate_schemes`' (`folds` restricts which folds
    are tested, e.g. one fold for a timing estimate)."""
    return cross_validate_schemes(data, [scheme], preset, seed, **options)[0]


def cross_validate_schemes(
    data: PolicyData,
    schemes: Sequence[Scheme | str],
    preset: TrainPreset,
    seed: int = 0,
    baseline: bool = False,
    classifiers: Sequence[str] = CLASSIFIERS,
    folds: Sequence[int] | None = None,
    progress: bool = True,
    otp_oversampling: bool | str | None = None,
    threads: int | None = None,
    stacked: bool | None = None,
    on_partial: Callable[[list[CvResult]], None] | None = None,
    recipe: FeatureRecipe = PUBLISHED_RECIPE,
    models: Sequence[str] = (),
    workers: int | None = None,
) -> list[CvResult]:
    """One CV per scheme. `stacked` (default `policy.stacked.cv_prefers_stacking`: small-batch presets
    such as `paper`, and every preset on 2+ cores) trains every fit of every scheme together in one
    lockstep stack, each fit as `train_classifier` would train it alone; otherwise fold by fold. `on_partial(results)`
    gets the figures of the fits finished so far each time one finishes (stacked runs last
    hours; a crash then keeps what was done). `recipe` makes the windows (feature rule,
    augmentation, OTP over-sampling; `otp_oversampling` overrides its over-sampling mode). `workers`:
    processes of the stacked trainer (`policy.stacked.train_stacked`; default 2 on 2+ cores)."""
    if otp_oversampling is not None:
        recipe = replace(recipe, otp_oversampling=otp_oversampling)
    models = check_models([*models, *(["logistic"] if baseline else [])])
    folds_run = list(range(NUM_FOLDS)) if folds is None else sorted(set(folds))
    set_torch_threads(threads)
    started = time.perf_counter()

    def new_results() -> list[CvResult]:
        return [
            CvResult(
                Scheme(scheme),
                preset,
                seed,
                data.fingerprint,
                list(data.names),
                folds_run,
                {c: ClassifierScore() for c in classifiers},
                [0] * NUM_FOLDS,
                [0] * NUM_FOLDS,
                recipe,
            )
            for scheme in schemes
        ]

    results = new_results()
    jobs = [(r, c, f) for r in results for c in classifiers for f in folds_run]
    names = "+".join(r.scheme.value for r in results)
    if cv_prefers_stacking(preset) if stacked is None else stacked:
        prepared: list[FoldData] = []

        def stack_jobs() -> Iterator[StackJob]:
            # One at a time, so only the stack's own copy of each training set stays in memory.
            bar = tqdm(
                jobs,
                desc=f"CV by {names} ({preset.name}): preparing folds",
                unit="fold",
                disable=not progress,
            )
            for result, classifier, fold in bar:
                fold_data = prepare_fold(data, result.scheme, classifier, fold, seed, recipe)
                job = StackJob(
                    fold_data.x_train,
                    fold_data.y_train,
                    fold_data.num_classes,
                    seed + fold,
                    name=f"{result.scheme.value} CV, {classifier}, fold {fold + 1}",
                )
                if not models:  # the other models are fitted after training, on the same training set
                    fold_data.x_train = fold_data.y_train = None
                prepared.append(fold_data)
                yield job

        done: dict[int, tuple[TrainedClassifier, np.ndarray]] = {}  # job index: (fit, its test predictions)
        scheme_row = {id(r): row for row, r in enumerate(results)}

        def fit_done(index: int, trained: TrainedClassifier) -> None:
            if on_partial is None:
                return
            done[index] = (trained, _predict_test(prepared[index], trained))
            if len(done) == len(jobs):
                return
            partial = new_results()  # rebuilt in job order, so the lists keep the fold order
            for i in sorted(done):
                _score_fold(
                    data, prepared[i], done[i][0], (), partial[scheme_row[id(jobs[i][0])]], done[i][1]
                )
            for result in partial:
                result.seconds = time.perf_counter() - started
            on_partial(partial)

        desc = f"CV by {names} ({preset.name}): {len(jobs)} fits stacked"
        trained_all = train_stacked(
            stack_jobs(), preset, progress=progress, desc=desc, on_done=fit_done, workers=workers
        )
        for i, ((result, _, _), fold_data, trained) in enumerate(zip(jobs, prepared, trained_all)):
            _score_fold(data, fold_data, trained, models, result, done[i][1] if i in done else None)
        for result in results:  # the shared wall time of all schemes
            result.seconds = time.perf_counter() - started
    else:
        finished = 0
        for result in results:
            scheme_started = time.perf_counter()
            bar = tqdm(
                [j for j in jobs if j[0] is result],
                desc=f"CV by {result.scheme.value} ({preset.name})",
                unit="fold",
                disable=not progress,
            )
            for _, classifier, fold in bar:
                bar.set_postfix_str(f"{classifier} fold {fold + 1}")
                fold_data = prepare_fold(data, result.scheme, classifier, fold, seed, recipe)
                trained = train_classifier(
                    fold_data.x_train, fold_data.y_train, fold_data.num_classes, preset, seed=seed + fold
                )
                _score_fold(data, fold_data, trained, models, result)
                result.seconds = time.perf_counter() - scheme_started
                finished += 1
                if on_partial is not None and finished < len(jobs):
                    on_partial(results)
    return results


def fold_split(
    data: PolicyData, classifier: str, scheme: Scheme | str, fold: int
) -> tuple[SampleSet, SampleSet]:
    """Training and test samples of one fold (before balancing and over-sampling)."""
    samples = data.samples[classifier]
    fold_ids = fold_of(samples, scheme, data.session_episodes)
    return samples.take(np.flatnonzero(fold_ids != fold)), samples.take(np.flatnonzero(fold_ids == fold))


@dataclass
class FoldData:
    classifier: str
    fold: int
    num_classes: int
    x_train: np.ndarray | None  # None once handed to the stacked trainer (unless the baseline needs it)
    y_train: np.ndarray | None
    x_test: np.ndarray
    y_test: np.ndarray
    test: SampleSet


def prepare_fold(
    data: PolicyData,
    scheme: Scheme,
    classifier: str,
    fold: int,
    seed: int,
    recipe: FeatureRecipe = PUBLISHED_RECIPE,
) -> FoldData:
    """One fold's training set (balanced / over-sampled) and test set, as the CV builds them."""
    train, test = fold_split(data, classifier, scheme, fold)
    rng = np.random.default_rng([seed, fold, CLASSIFIERS.index(classifier)])
    x_train, y_train = data.arrays(classifier, train, rng, training=True, recipe=recipe)
    x_test, y_test = data.arrays(classifier, test, rng, training=False, recipe=recipe)
    return FoldData(classifier, fold, len(classes_of(classifier)), x_train, y_train, x_test, y_test, test)


def _predict_test(fold_data: FoldData, trained: TrainedClassifier) -> np.ndarray:
    return trained.predict(fold_data.x_test) if len(fold_data.x_test) else np.zeros(0, np.int64)


def _score_fold(
    data: PolicyData,
    fold_data: FoldData,
    trained: TrainedClassifier,
    models: Sequence[str],
    result: CvResult,
    predicted: np.ndarray | None = None,
) -> None:
    x_train, y_train, x_test, y_test = (
        fold_data.x_train,
        fold_data.y_train,
        fold_data.x_test,
        fold_data.y_test,
    )
    predicted = _predict_test(fold_data, trained) if predicted is None else predicted
    score = result.scores[fold_data.classifier]
    score.folds.append(fold_data.fold)
    score.fold_accuracies.append(_accuracy(predicted, y_test))
    score.fold_test_sizes.append(len(y_test))
    score.fold_epochs.append(trained.epochs)
    score.fold_seconds.append(trained.seconds)
    if models and x_train is not None and y_train is not None:
        cnn_probs = trained.probabilities(x_test) if "ensemble" in models else None
        seed = result.seed + fold_data.fold
        others = compare_models(models, x_train, y_train, x_test, fold_data.num_classes, cnn_probs, seed)
        for name, other in others.items():
            accuracy = _accuracy(other, y_test) if len(x_test) else float("nan")
            if name == "logistic":
                score.baseline_fold_accuracies.append(accuracy)
            else:
                score.model_fold_accuracies.setdefault(name, []).append(accuracy)
    if fold_data.classifier == "otp" and len(y_test):
        # OTP test sets are not resampled, so the windows line up with the test samples.
        fifth = episode_fifth(fold_data.test, data.session_episodes)
        for n in range(NUM_FOLDS):
            at = fifth == n
            result.otp_fifth_correct[n] += int(np.sum(predicted[at] == y_test[at]))
            result.otp_fifth_total[n] += int(np.sum(at))

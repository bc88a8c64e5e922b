"""Train all four classifiers on all the data and save them as one bundle (`handover-console train`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
from tqdm import tqdm

from policy.bundle import PolicyBundle, save_bundle
from policy.dataset import PolicyData
from policy.features import PUBLISHED_RECIPE, FeatureRecipe
from policy.labels import CLASSIFIERS, classes_of
from policy.stacked import StackJob, prefers_stacking, train_stacked
from policy.temporal import context_arrays
from policy.train import TrainPreset, set_torch_threads, train_classifier


def train_bundle(
    data: PolicyData,
    out_dir: str | Path,
    preset: TrainPreset,
    seed: int = 0,
    *,
    classifiers: Sequence[str] = CLASSIFIERS,
    parent_version: str | None = None,
    cv_metrics: dict | Callable[[], dict | None] | None = None,
    command: str | None = None,
    progress: bool = True,
    threads: int | None = None,
    stacked: bool | None = None,
    recipe: FeatureRecipe = PUBLISHED_RECIPE,
) -> PolicyBundle:
    """Windows are made by `recipe` (feature rule, augmentation, OTP over-sampling; recorded in the
    manifest); `recipe.model` `ensemble` also fits each classifier's logistic and boosting members.
    `stacked` (default: for small-batch presets such as `paper`) trains the four fits in one
    lockstep stack (policy.stacked), each as `train_classifier` would train it alone."""
    if not data.names:
        raise ValueError("no training sessions given")
    set_torch_threads(threads)
    sets, contexts = {}, {}
    for i, classifier in enumerate(classifiers):
        rng = np.random.default_rng([seed, 99, i])
        samples = data.samples[classifier]
        if recipe.context:  # windows and their context vectors from the same histories (policy.temporal)
            x, contexts[classifier], y = context_arrays(data.poses, classifier, samples, rng, True, recipe)
        else:
            x, y = data.arrays(classifier, samples, rng, training=True, recipe=recipe)
        if len(np.unique(y)) < 2:
            raise ValueError(
                f"classifier {classifier!r}: the data has only class(es) {sorted(set(y.tolist()))} of "
                f"{list(classes_of(classifier))}; are there episodes in these sessions?"
            )
        sets[classifier] = (x, y, len(classes_of(classifier)), seed + i)
    if prefers_stacking(preset) if stacked is None else stacked:
        jobs = [StackJob(x, y, n, s) for x, y, n, s in sets.values()]
        results = dict(
            zip(
                sets,
                train_stacked(jobs, preset, progress=progress, desc=f"training ({preset.name}, stacked)"),
            )
        )
    else:
        results = {}
        for classifier in tqdm(
            sets, desc=f"training ({preset.name})", unit="classifier", disable=not progress
        ):
            x, y, n, s = sets[classifier]
            results[classifier] = train_classifier(x, y, n, preset, seed=s)
    trained = {c: (r.model.weights(), r.mean, r.std) for c, r in results.items()}
    members = None
    if recipe.model == "ensemble":  # the logistic and boosting members on the CNN's training windows
        from policy.comparison import fit_members

        members = {c: fit_members(x, y, n, s, context=contexts.get(c)) for c, (x, y, n, s) in sets.items()}
    samples = {c: len(sets[c][1]) for c in sets}
    epochs = {c: r.epochs for c, r in results.items()}
    return save_bundle(
        out_dir,
        trained,
        preset=preset.as_dict(),
        seed=seed,
        training_data={"fingerprint": data.fingerprint, "sessions": list(data.names), "labels": data.labels},
        training_samples=samples,
        epochs=epochs,
        parent_version=parent_version,
        cv_metrics=cv_metrics() if callable(cv_metrics) else cv_metrics,
        command=command,
        recipe=recipe,
        members=members,
    )

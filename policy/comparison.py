"""Other classifiers beside the CNN, fitted on the same training windows and scored on the same test
windows: gradient boosting and a small ensemble (the logistic baseline lives in policy.baseline).

- `hgb`: scikit-learn's `HistGradientBoostingClassifier` on the flattened window (500 values) plus
  per-keypoint motion over the window (last step minus first, 75 values): at most 200 trees of
  depth-limited leaves (31), learning rate 0.1, early stopping on a seeded 10 % validation split.
- `ensemble`: the mean of the CNN's, the logistic baseline's and `hgb`'s class probabilities.

Bundles of kind `ensemble` (policy.ensemble, policy.bundle format 2) hold all three per classifier.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from policy.baseline import LogisticBaseline
from policy.ensemble import NumpyForest, forest_inputs, logistic_inputs, member_arrays

MODELS: tuple[str, ...] = ("logistic", "hgb", "ensemble")  # beside the CNN, in report order


def check_models(names: Sequence[str]) -> list[str]:
    unknown = [n for n in names if n not in MODELS]
    if unknown:
        raise ValueError(f"unknown model {unknown[0]!r}; expected some of {', '.join(MODELS)}")
    return [m for m in MODELS if m in names]


@dataclass
class Boosting:
    model: object

    @classmethod
    def fit(
        cls,
        windows: np.ndarray,
        labels: np.ndarray,
        seed: int = 0,
        threads: int | None = 1,
        max_iter: int = 200,
        extra: np.ndarray | None = None,
    ) -> Boosting:
        """`extra` (n, k): more inputs per window after `boosting_features` (e.g. policy.temporal's)."""
        from sklearn.ensemble import HistGradientBoostingClassifier
        from threadpoolctl import threadpool_limits

        model = HistGradientBoostingClassifier(
            max_iter=max_iter,
            learning_rate=0.1,
            max_leaf_nodes=31,
            early_stopping=True,
            validation_fraction=0.1,
            n_iter_no_change=10,
            random_state=seed,
        )
        with threadpool_limits(threads):
            model.fit(forest_inputs(windows, extra), labels)
        return cls(model)

    def forest(self, num_classes: int) -> NumpyForest:
        """The trees as numpy arrays, for a bundle (same probabilities as `probabilities`)."""
        return NumpyForest.from_sklearn(self.model, num_classes)

    def probabilities(
        self, windows: np.ndarray, num_classes: int, extra: np.ndarray | None = None
    ) -> np.ndarray:
        out = np.zeros((len(windows), num_classes))
        classes = self.model.classes_
        if len(classes) == 1:  # trained on one class only: it is certain
            out[:, classes[0]] = 1.0
            return out
        out[:, classes] = self.model.predict_proba(forest_inputs(windows, extra))  # absent classes: 0
        return out


def fit_members(
    x_train: np.ndarray,
    y_train: np.ndarray,
    num_classes: int,
    seed: int = 0,
    threads: int | None = 1,
    context: np.ndarray | None = None,
) -> dict[str, np.ndarray]:
    """The ensemble's logistic and gradient-boosting members fitted on a CNN's training windows (and
    their context vectors, policy.temporal, if given), as the arrays a bundle of kind `ensemble` holds
    (policy.ensemble.member_arrays)."""
    logistic = LogisticBaseline.fit(logistic_inputs(x_train, context), y_train, num_classes).numpy_model()
    forest = Boosting.fit(x_train, y_train, seed, threads, extra=context).forest(num_classes)
    return member_arrays(logistic, forest)


def compare_models(
    models: Sequence[str],
    x_train: np.ndarray,
    y_train: np.ndarray,
    x_test: np.ndarray,
    num_classes: int,
    cnn_probabilities: np.ndarray,
    seed: int = 0,
    threads: int | None = 1,
) -> dict[str, np.ndarray]:
    """Predicted classes of the test windows per model asked for (the ensemble fits what it needs)."""
    wanted = check_models(models)
    need = set(wanted) | ({"logistic", "hgb"} if "ensemble" in wanted else set())
    probs: dict[str, np.ndarray] = {}
    if "logistic" in need:
        probs["logistic"] = LogisticBaseline.fit(x_train, y_train, num_classes).probabilities(x_test)
    if "hgb" in need:
        probs["hgb"] = Boosting.fit(x_train, y_train, seed, threads).probabilities(x_test, num_classes)
    if "ensemble" in need:
        probs["ensemble"] = (cnn_probabilities + probs["logistic"] + probs["hgb"]) / 3.0
    return {m: p.argmax(axis=1) for m, p in probs.items() if m in need}

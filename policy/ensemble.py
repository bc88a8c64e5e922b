"""The `ensemble` model kind: the CNN, the logistic baseline and gradient boosting, probabilities averaged.

Numpy only (no torch, no scikit-learn), so the server's runtime can evaluate a bundle of this kind
without importing either (tests/policy/test_runtime_imports.py). Training lives in policy.baseline
(logistic) and policy.comparison (gradient boosting); here are the members' exported arrays and
their forward passes:

- logistic: per-value mean and std of the flattened window (500), weight (500, classes), bias;
- gradient boosting: scikit-learn's `HistGradientBoostingClassifier` exported as flat node arrays
  (every tree's nodes one after another; a leaf points to itself), so all trees are walked together,
  one vectorised step per tree level. Inputs: `boosting_features` (the window and each keypoint's
  motion over it). Equal to scikit-learn's `predict_proba` for finite inputs (a test checks it).

In a bundle the member arrays sit beside the CNN's tensors in `weights.npz` as
`<classifier>/logistic.<name>` and `<classifier>/hgb.<name>` (policy.bundle, format 2).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from policy.features import MODELS as MODEL_KINDS
from policy.keypoints import NUM_KEYPOINTS, VALUES_PER_KEYPOINT
from policy.network_numpy import NumpyHandoverCNN, softmax

ENSEMBLE_MEMBERS: tuple[str, ...] = ("cnn", "logistic", "hgb")
MEMBER_PREFIXES: tuple[str, ...] = ("logistic.", "hgb.")  # weight keys of the non-CNN members


def check_model_kind(kind: str) -> str:
    if kind not in MODEL_KINDS:
        raise ValueError(f"unknown model kind {kind!r}; expected one of {', '.join(MODEL_KINDS)}")
    return kind


def boosting_features(windows: np.ndarray) -> np.ndarray:
    """(n, steps, 100) windows -> (n, steps*100 + 75): the window flattened, then per keypoint the
    motion of x, y, z from its first step to its last."""
    n, steps = windows.shape[:2]
    k = windows.reshape(n, steps, NUM_KEYPOINTS, VALUES_PER_KEYPOINT)
    motion = (k[:, -1, :, :3] - k[:, 0, :, :3]).reshape(n, -1)
    return np.concatenate([windows.reshape(n, -1), motion], axis=1)


def logistic_probabilities(
    windows: np.ndarray, mean: np.ndarray, std: np.ndarray, weight: np.ndarray, bias: np.ndarray
) -> np.ndarray:
    """Multinomial logistic regression on the standardised flattened window."""
    flat = (windows.reshape(len(windows), -1) - mean) / std
    return softmax(flat @ weight + bias)


@dataclass
class NumpyLogistic:
    mean: np.ndarray
    std: np.ndarray
    weight: np.ndarray  # (features, classes)
    bias: np.ndarray

    def probabilities(self, windows: np.ndarray) -> np.ndarray:
        return logistic_probabilities(windows, self.mean, self.std, self.weight, self.bias)

    def arrays(self) -> dict[str, np.ndarray]:
        return {"mean": self.mean, "std": self.std, "weight": self.weight, "bias": self.bias}


@dataclass
class NumpyForest:
    """Gradient-boosted trees as flat arrays; `probabilities` of (n, features) inputs."""

    feature: np.ndarray  # int32 (nodes,): the input a split reads (0 at leaves)
    threshold: np.ndarray  # float64 (nodes,): go left when input <= threshold (+inf at leaves)
    left: np.ndarray  # int32 (nodes,): global node index; a leaf points to itself
    right: np.ndarray
    value: np.ndarray  # float64 (nodes,): a leaf's raw score (0 at splits)
    roots: np.ndarray  # int32 (trees,)
    output: np.ndarray  # int32 (trees,): which raw score a tree adds to
    baseline: np.ndarray  # float64 (outputs,)
    classes: np.ndarray  # int64: the class index of each probability column the model knows
    num_classes: int
    depth: int  # levels to walk (the deepest leaf's depth)

    def __post_init__(self) -> None:
        # child[2 * node + (input <= threshold)]: right then left, so one lookup takes either branch
        self._child = np.stack([self.right, self.left], axis=1).reshape(-1).astype(np.intp)
        self._feature = self.feature.astype(np.intp)
        self._roots = self.roots.astype(np.intp)
        # the next node of every node when its input is <= threshold (left) or not: right + go * step
        self._right = self.right.astype(np.intp)
        self._step_left = self.left.astype(np.intp) - self._right

    @classmethod
    def from_sklearn(cls, model, num_classes: int) -> NumpyForest:
        """Export a fitted `HistGradientBoostingClassifier` (numerical features, no categorical)."""
        parts, roots, output, offset = [], [], [], 0
        for iteration in model._predictors:
            for k, predictor in enumerate(iteration):
                nodes = predictor.nodes
                if np.any(nodes["is_categorical"]):
                    raise ValueError("categorical splits are not supported")
                parts.append(nodes)
                roots.append(offset)
                output.append(k)
                offset += len(nodes)
        nodes = np.concatenate(parts) if parts else np.zeros(0, dtype=[("is_leaf", "u1")])
        leaf = nodes["is_leaf"].astype(bool)
        index = np.arange(len(nodes), dtype=np.int64)
        base = np.repeat(np.array(roots, np.int64), [len(p) for p in parts])  # each node's tree offset
        return cls(
            feature=np.where(leaf, 0, nodes["feature_idx"]).astype(np.int32),
            threshold=np.where(leaf, np.inf, nodes["num_threshold"]).astype(np.float64),
            left=np.where(leaf, index, base + nodes["left"]).astype(np.int32),
            right=np.where(leaf, index, base + nodes["right"]).astype(np.int32),
            value=np.where(leaf, nodes["value"], 0.0).astype(np.float64),
            roots=np.array(roots, np.int32),
            output=np.array(output, np.int32),
            baseline=np.asarray(model._baseline_prediction, np.float64).reshape(-1),
            classes=np.asarray(model.classes_, np.int64),
            num_classes=num_classes,
            depth=int(nodes["depth"].max()) if len(nodes) else 0,
        )

    def arrays(self) -> dict[str, np.ndarray]:
        out = {
            k: getattr(self, k)
            for k in (
                "feature",
                "threshold",
                "left",
                "right",
                "value",
                "roots",
                "output",
                "baseline",
                "classes",
            )
        }
        out["shape"] = np.array([self.num_classes, self.depth], np.int64)
        return out

    @classmethod
    def from_arrays(cls, a: Mapping[str, np.ndarray]) -> NumpyForest:
        num_classes, depth = (int(v) for v in a["shape"])
        forest = cls(
            *(np.asarray(a[k]) for k in ("feature", "threshold", "left", "right", "value")),
            roots=np.asarray(a["roots"]),
            output=np.asarray(a["output"]),
            baseline=np.asarray(a["baseline"]),
            classes=np.asarray(a["classes"]),
            num_classes=num_classes,
            depth=depth,
        )
        forest.check()
        return forest

    def check(self) -> None:
        n = len(self.feature)
        if not all(len(getattr(self, k)) == n for k in ("threshold", "left", "right", "value")):
            raise ValueError("node arrays of different lengths")
        for name in ("left", "right", "roots"):
            a = getattr(self, name)
            if len(a) and (a.min() < 0 or a.max() >= n):
                raise ValueError(f"{name} points outside the {n} nodes")
        outputs = max(len(self.baseline), 1)
        if len(self.output) != len(self.roots) or np.any(self.output != np.arange(len(self.roots)) % outputs):
            raise ValueError("trees are not one per raw score per boosting iteration, in order")
        if len(self.classes) and (self.classes.min() < 0 or self.classes.max() >= self.num_classes):
            raise ValueError(f"classes {self.classes.tolist()} outside 0..{self.num_classes - 1}")

    def raw(self, x: np.ndarray) -> np.ndarray:
        """(n, features) -> (n, outputs) raw scores: every tree of every input walked at once, one
        level per pass (a leaf points to itself, so paths that end early stay put)."""
        x = np.asarray(x, np.float64)
        n = len(x)
        node = self._leaf_of_one(x[0]) if n == 1 else self._leaves(x)
        # Trees come iteration by iteration, one per raw score: tree t adds to score t % outputs.
        outputs = len(self.baseline)
        return self.value[node].reshape(n, -1, outputs).sum(axis=1) + self.baseline

    def _leaves(self, x: np.ndarray) -> np.ndarray:
        """Each input's leaf in every tree, (n * trees,): one gather per level for all of them."""
        n, width = x.shape
        flat = x.ravel()
        trees = len(self._roots)
        node = np.tile(self._roots, n)
        offset = np.repeat(np.arange(n, dtype=np.intp) * width, trees)
        for _ in range(self.depth):
            go_left = flat[offset + self._feature[node]] <= self.threshold[node]
            node = self._child[2 * node + go_left]
        return node

    def _leaf_of_one(self, x: np.ndarray) -> np.ndarray:
        """One input's leaf in every tree (a runner's step): every node's branch decided at once (one
        comparison over all the nodes), then one lookup per level; the same comparisons as `_leaves`,
        so the same leaves, 3-4x faster for one input (slower for many: the work grows with the
        nodes, not the paths)."""
        following = self._right + (x.take(self._feature) <= self.threshold) * self._step_left  # no np.where:
        # on int64 arrays of ~35,000 nodes it costs 3x this
        node = self._roots
        for _ in range(self.depth):
            node = following.take(node)
        return node

    def probabilities(self, x: np.ndarray) -> np.ndarray:
        out = np.zeros((len(x), self.num_classes))
        if len(self.classes) == 1:  # trained on one class only: it is certain
            out[:, self.classes[0]] = 1.0
            return out
        raw = self.raw(x)
        if raw.shape[1] == 1:  # binary: the score is the log-odds of the second class
            p = 1.0 / (1.0 + np.exp(-raw[:, 0]))
            known = np.stack([1.0 - p, p], axis=1)
        else:
            known = softmax(raw)
        out[:, self.classes] = known  # classes the training set lacked: 0
        return out


def logistic_inputs(windows: np.ndarray, context: np.ndarray | None) -> np.ndarray:
    """The logistic member's input: the flattened window, then the context vector if any."""
    flat = windows.reshape(len(windows), -1)
    return flat if context is None else np.concatenate([flat, context], axis=1)


def forest_inputs(windows: np.ndarray, context: np.ndarray | None) -> np.ndarray:
    """The boosting member's input: `boosting_features`, then the context vector if any."""
    x = boosting_features(windows)
    return x if context is None else np.concatenate([x, context], axis=1)


class NumpyEnsemble:
    """The members' class probabilities on the same windows, averaged with equal weights. With
    `context_width` > 0 the logistic and boosting members also read a context vector of that many
    values per window (policy.temporal); the CNN reads the window only."""

    def __init__(
        self, cnn: NumpyHandoverCNN, logistic: NumpyLogistic, forest: NumpyForest, context_width: int = 0
    ):
        self.cnn, self.logistic, self.forest = cnn, logistic, forest
        self.num_classes = cnn.num_classes
        self.context_width = int(context_width)
        width = len(cnn.mean) * cnn.window + self.context_width
        if len(logistic.mean) != width or logistic.weight.shape[0] != width:
            raise ValueError(f"the logistic member reads {len(logistic.mean)} inputs, expected {width}")
        forest_width = width + NUM_KEYPOINTS * 3
        if len(forest.feature) and int(forest.feature.max()) >= forest_width:
            raise ValueError(f"the boosting member reads input {int(forest.feature.max())} of {forest_width}")

    def member_probabilities(
        self, windows: np.ndarray, context: np.ndarray | None = None, cnn: np.ndarray | None = None
    ) -> dict[str, np.ndarray]:
        """Each member's probabilities; `cnn`: the CNN member's on these windows if already computed
        (policy.joint_models)."""
        if (context is None) != (self.context_width == 0):
            raise ValueError(
                f"this ensemble reads a context of {self.context_width} values per window"
                if self.context_width
                else "this ensemble reads no context"
            )
        if context is not None and context.shape != (len(windows), self.context_width):
            raise ValueError(
                f"context of shape {context.shape}, expected ({len(windows)}, {self.context_width})"
            )
        return {
            "cnn": self.cnn.probabilities(windows) if cnn is None else cnn,
            "logistic": self.logistic.probabilities(logistic_inputs(windows, context)),
            "hgb": self.forest.probabilities(forest_inputs(windows, context)),
        }

    def probabilities(
        self, windows: np.ndarray, context: np.ndarray | None = None, cnn: np.ndarray | None = None
    ) -> np.ndarray:
        return sum(self.member_probabilities(windows, context, cnn).values()) / len(ENSEMBLE_MEMBERS)


def model_probabilities(
    model: NumpyHandoverCNN | NumpyEnsemble,
    windows: np.ndarray,
    context: np.ndarray | None,
    cnn: np.ndarray | None = None,
) -> np.ndarray:
    """A bundle model's probabilities: the context goes to an ensemble that reads one, never to a CNN;
    `cnn`: the probabilities of the model's CNN (`cnn_of`) on these windows if already computed."""
    if isinstance(model, NumpyEnsemble):
        return model.probabilities(windows, context if model.context_width else None, cnn)
    return model.probabilities(windows) if cnn is None else cnn


def cnn_of(model: NumpyHandoverCNN | NumpyEnsemble) -> NumpyHandoverCNN:
    """A bundle model's CNN: the model itself, or an ensemble's CNN member."""
    return model.cnn if isinstance(model, NumpyEnsemble) else model


def member_arrays(logistic: NumpyLogistic, forest: NumpyForest) -> dict[str, np.ndarray]:
    """The non-CNN members' arrays under their weight-key prefixes."""
    return {f"logistic.{k}": v for k, v in logistic.arrays().items()} | {
        f"hgb.{k}": v for k, v in forest.arrays().items()
    }


def split_member_arrays(weights: Mapping[str, np.ndarray]) -> tuple[dict, dict, dict]:
    """A classifier's weights -> (CNN tensors, logistic arrays, forest arrays)."""
    cnn, logistic, forest = {}, {}, {}
    for key, array in weights.items():
        if key.startswith("logistic."):
            logistic[key[len("logistic.") :]] = array
        elif key.startswith("hgb."):
            forest[key[len("hgb.") :]] = array
        else:
            cnn[key] = array
    return cnn, logistic, forest

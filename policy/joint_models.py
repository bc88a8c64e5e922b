"""A decision point's models on one window together (the runner's steps with two classifiers: a timing
one and OTP), each model's probabilities bit for bit its own (tests/policy/test_context_builder.py).

- `JointCNN(cnns).probabilities(x)` is `[cnn.probabilities(x) for cnn in cnns]`: the layers of all
  models stacked on a leading model axis, so each numpy call does the work of all. Numpy's matmul
  multiplies a stack one matrix pair after another with the same BLAS call as one model alone (same
  shapes, same operands); normalisation, bias, ReLU and batch norm are elementwise, the same operation
  per value; the output layers (the class counts differ) and softmax run per model.
- `DecisionModels(models).probabilities(windows, context)` is `[model_probabilities(m, windows,
  context) for m in models]`, the CNNs (an ensemble's CNN member) joint where there are several of
  this code's network. (Walking two classifiers' boosted trees together as well was measured: no
  gain over each forest's one-input walk, so they stay apart.)
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from policy.ensemble import cnn_of, model_probabilities
from policy.network_numpy import NumpyHandoverCNN, softmax


class JointCNN:
    def __init__(self, cnns: Sequence[NumpyHandoverCNN]):
        self.cnns = tuple(cnns)
        if len({c.window for c in self.cnns}) != 1:
            raise ValueError(f"CNNs of different window lengths {sorted({c.window for c in self.cnns})}")
        self.mean = np.stack([c.mean for c in self.cnns])[:, None, None, :]
        self.inv_std = np.stack([c.inv_std for c in self.cnns])[:, None, None, :]
        self.layers = []
        for i in range(len(self.cnns[0].layers)):
            matrix, bias, scale, shift = (np.stack([c.layers[i][j] for c in self.cnns]) for j in range(4))
            # (models, 1, ...) to broadcast over the batch; the per-channel vectors also over the steps
            self.layers.append(
                (matrix[:, None], bias[:, None, None], scale[:, None, None], shift[:, None, None])
            )
        self.dense_w = np.stack([c.dense_w for c in self.cnns])
        self.dense_b = np.stack([c.dense_b for c in self.cnns])[:, None]

    def probabilities(self, x: np.ndarray) -> list[np.ndarray]:
        """(batch, window, 100) windows -> per model (batch, classes) probabilities."""
        h = (x.astype(np.float32, copy=False) - self.mean) * self.inv_std  # (models, batch, steps, 100)
        models, batch, steps = h.shape[:3]
        for matrix, bias, scale, shift in self.layers:
            padded = np.zeros((models, batch, steps + 2, h.shape[3]), np.float32)
            padded[:, :, 1:-1] = h
            cols = np.concatenate(
                [padded[:, :, 0:steps], padded[:, :, 1 : steps + 1], padded[:, :, 2 : steps + 2]], axis=3
            )
            h = cols @ matrix
            h += bias
            np.maximum(h, 0.0, out=h)
            h *= scale
            h += shift
        h = h.reshape(models, batch, -1) @ self.dense_w + self.dense_b
        np.maximum(h, 0.0, out=h)
        return [softmax(h[i] @ c.out_w + c.out_b) for i, c in enumerate(self.cnns)]


class DecisionModels:
    def __init__(self, models: Sequence):
        self.models = tuple(models)
        cnns = [cnn_of(m) for m in self.models]
        several = len(self.models) > 1
        self._cnn = JointCNN(cnns) if several and all(isinstance(c, NumpyHandoverCNN) for c in cnns) else None

    def probabilities(self, windows: np.ndarray, context: np.ndarray | None) -> list[np.ndarray]:
        """Each model's probabilities of windows (batch, steps, 100) and their context vectors (or None)."""
        cnn = [None] * len(self.models) if self._cnn is None else self._cnn.probabilities(windows)
        return [model_probabilities(m, windows, context, c) for m, c in zip(self.models, cnn)]

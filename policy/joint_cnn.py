"""Several classifiers' CNNs on the same windows in one pass (the runner's decision points with two
classifiers: a timing one and OTP).

`JointCNN(cnns).probabilities(x)` is `[cnn.probabilities(x) for cnn in cnns]` bit for bit
(tests/policy/test_context_builder.py): the layers of all models stacked on a leading model axis, so
each numpy call does the work of all models at once. Numpy's matmul multiplies a stack one matrix
pair after another with the same BLAS call as one model alone (same shapes, same operands), and the
normalisation, bias, ReLU and batch-norm steps are elementwise, the same operation per value; the
output layers (the classifiers' class counts differ) and softmax run per model as in
`NumpyHandoverCNN`. Same architecture needed (policy.bundle checks it on load).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from policy.network_numpy import NumpyHandoverCNN, softmax


class JointCNN:
    def __init__(self, cnns: Sequence[NumpyHandoverCNN]):
        self.cnns = tuple(cnns)
        windows = {c.window for c in self.cnns}
        if len(windows) != 1:
            raise ValueError(f"CNNs of different window lengths {sorted(windows)}")
        self.window = windows.pop()
        self.mean = np.stack([c.mean for c in self.cnns])[:, None, None, :]
        self.inv_std = np.stack([c.inv_std for c in self.cnns])[:, None, None, :]
        self.layers = [
            tuple(
                np.stack([c.layers[i][j] for c in self.cnns])[:, None]
                if j == 0
                else np.stack([c.layers[i][j] for c in self.cnns])[:, None, None]
                for j in range(4)
            )
            for i in range(len(self.cnns[0].layers))
        ]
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

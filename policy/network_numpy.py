"""The published network's shape and a pure-numpy eval-mode copy of it, with no torch import.

`NumpyHandoverCNN` evaluates a trained `policy.model.HandoverCNN` with numpy
only: one step for one robot is a handful of tiny matrix products, which runs
in tens of microseconds where torch's per-op dispatch costs far more (bench/).
Kept apart from `policy.model` so the server and the runtime load a bundle
without importing torch (about 2.8 s and 300 MB at start-up).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from policy.keypoints import POSE_DIM

CONV_FILTERS: tuple[int, ...] = (8, 8, 8, 16, 16, 16)
KERNEL_SIZE = 3
DENSE_UNITS = 8
BN_EPS = 1e-3  # as Keras' BatchNormalization, which the published model used
STD_FLOOR = 1e-3  # features that never move (e.g. always-zero) are not blown up


@dataclass(frozen=True)
class Architecture:
    """What a bundle must match to be loaded into this code."""

    name: str = "HandoverCNN"
    conv_filters: tuple[int, ...] = CONV_FILTERS
    kernel_size: int = KERNEL_SIZE
    dense_units: int = DENSE_UNITS
    features: int = POSE_DIM

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "conv_filters": list(self.conv_filters),
            "kernel_size": self.kernel_size,
            "dense_units": self.dense_units,
            "features": self.features,
        }


def normalisation_stats(windows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-feature mean and std over all samples and steps of (n, window, 100) training windows."""
    flat = windows.reshape(-1, windows.shape[-1]).astype(np.float64)
    return flat.mean(axis=0), np.maximum(flat.std(axis=0), STD_FLOOR)


def softmax(logits: np.ndarray) -> np.ndarray:
    z = logits - logits.max(axis=-1, keepdims=True)
    e = np.exp(z)
    return e / e.sum(axis=-1, keepdims=True)


class NumpyHandoverCNN:
    """Eval-mode forward pass of a trained `HandoverCNN` in float32 numpy."""

    def __init__(self, weights: dict[str, np.ndarray], mean: np.ndarray, std: np.ndarray, window: int):
        self.window = window
        self.mean = np.asarray(mean, np.float32)
        self.inv_std = (1.0 / np.maximum(np.asarray(std, np.float64), STD_FLOOR)).astype(np.float32)
        self.layers: list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
        for i in range(len(CONV_FILTERS)):
            conv, bn = f"convs.{3 * i}", f"convs.{3 * i + 2}"
            w = weights[f"{conv}.weight"]  # (out, in, k)
            # im2col layout: row k*in + c of the matrix multiplies input channel c at time offset k.
            matrix = np.ascontiguousarray(w.transpose(2, 1, 0).reshape(-1, w.shape[0]), np.float32)
            scale = weights[f"{bn}.weight"] / np.sqrt(weights[f"{bn}.running_var"] + BN_EPS)
            shift = weights[f"{bn}.bias"] - weights[f"{bn}.running_mean"] * scale
            self.layers.append(
                (
                    matrix,
                    weights[f"{conv}.bias"].astype(np.float32),
                    scale.astype(np.float32),
                    shift.astype(np.float32),
                )
            )
        dense = weights["dense.weight"]  # (8, channels*window) in torch's (channel, time) flatten order
        channels = CONV_FILTERS[-1]
        # Reorder to (time, channel) flatten order, which is how the numpy activations are laid out.
        self.dense_w = np.ascontiguousarray(
            dense.reshape(-1, channels, window).transpose(2, 1, 0).reshape(window * channels, -1), np.float32
        )
        self.dense_b = weights["dense.bias"].astype(np.float32)
        self.out_w = np.ascontiguousarray(weights["out.weight"].T, np.float32)
        self.out_b = weights["out.bias"].astype(np.float32)
        self.num_classes = self.out_b.shape[0]

    def probabilities(self, x: np.ndarray) -> np.ndarray:
        """(batch, window, 100) windows -> (batch, classes) probabilities."""
        h = (x.astype(np.float32, copy=False) - self.mean) * self.inv_std
        batch, steps = h.shape[0], h.shape[1]
        for matrix, bias, scale, shift in self.layers:
            padded = np.zeros((batch, steps + 2, h.shape[2]), np.float32)
            padded[:, 1:-1] = h
            cols = np.concatenate(
                [padded[:, 0:steps], padded[:, 1 : steps + 1], padded[:, 2 : steps + 2]], axis=2
            )
            h = cols @ matrix
            h += bias
            np.maximum(h, 0.0, out=h)
            h *= scale
            h += shift
        h = h.reshape(batch, -1) @ self.dense_w + self.dense_b
        np.maximum(h, 0.0, out=h)
        return softmax(h @ self.out_w + self.out_b)

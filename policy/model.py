"""`HandoverCNN`, the published network, and a pure-numpy copy of it for the runtime.

Layers: input normalisation (per pose feature), six Conv1D over time with
[8, 8, 8, 16, 16, 16] filters (kernel 3, same padding, ReLU, then batch norm),
a dense layer of 8 (ReLU) and an output of 2 or 3 classes (softmax is applied
by the caller / the loss).

`NumpyHandoverCNN` evaluates a trained network in eval mode with numpy only:
one step for one robot is a handful of tiny matrix products, which runs in tens
of microseconds where torch's per-op dispatch costs far more (bench/).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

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


class HandoverCNN(nn.Module):
    """Input (batch, window, 100) pose windows -> (batch, classes) logits."""

    def __init__(self, num_classes: int, window: int = 5, features: int = POSE_DIM):
        super().__init__()
        self.num_classes, self.window, self.features = num_classes, window, features
        self.register_buffer("input_mean", torch.zeros(features))
        self.register_buffer("input_std", torch.ones(features))
        layers: list[nn.Module] = []
        channels = features
        for filters in CONV_FILTERS:
            layers += [
                nn.Conv1d(channels, filters, KERNEL_SIZE, padding="same"),
                nn.ReLU(),
                nn.BatchNorm1d(filters, eps=BN_EPS),
            ]
            channels = filters
        self.convs = nn.Sequential(*layers)
        self.dense = nn.Linear(channels * window, DENSE_UNITS)
        self.out = nn.Linear(DENSE_UNITS, num_classes)

    def set_normalisation(self, mean: np.ndarray, std: np.ndarray) -> None:
        self.input_mean.copy_(torch.as_tensor(mean, dtype=torch.float32))
        self.input_std.copy_(torch.as_tensor(np.maximum(std, STD_FLOOR), dtype=torch.float32))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = (x - self.input_mean) / self.input_std  # (batch, time, channels)
        batch, steps = x.shape[0], x.shape[1]
        # Same maths as nn.Conv1d(padding="same") + BatchNorm1d, computed as one matrix product
        # per layer on (batch, time, channels): on a CPU this trains ~4x faster than
        # torch's convolution kernels at these tiny sizes (bench/bench_policy_training.py).
        for i in range(0, len(self.convs), 3):
            conv, bn = self.convs[i], self.convs[i + 2]
            padded = nn.functional.pad(x, (0, 0, 1, 1))
            cols = torch.cat([padded[:, k : k + steps] for k in range(KERNEL_SIZE)], dim=2)
            weight = conv.weight.permute(0, 2, 1).reshape(conv.out_channels, -1)
            x = torch.relu(nn.functional.linear(cols, weight, conv.bias))
            x = bn(x.reshape(batch * steps, -1)).reshape(batch, steps, -1)
        # Flatten in torch's (channel, time) order so the weights mean what Conv1d's would.
        x = torch.relu(self.dense(x.transpose(1, 2).flatten(1)))
        return self.out(x)

    def reference_forward(self, x: torch.Tensor) -> torch.Tensor:
        """The textbook layer-by-layer forward (nn.Conv1d modules); tests check it equals `forward`."""
        x = (x - self.input_mean) / self.input_std
        x = self.convs(x.transpose(1, 2))
        return self.out(torch.relu(self.dense(x.flatten(1))))

    def weights(self) -> dict[str, np.ndarray]:
        """Learned tensors (and batch-norm running stats) as float32 arrays, without the normalisation buffers."""
        return {
            k: v.detach().cpu().numpy().astype(np.float32)
            for k, v in self.state_dict().items()
            if k not in ("input_mean", "input_std") and not k.endswith("num_batches_tracked")
        }

    @classmethod
    def from_weights(
        cls, weights: dict[str, np.ndarray], mean: np.ndarray, std: np.ndarray, window: int
    ) -> "HandoverCNN":
        num_classes = int(weights["out.weight"].shape[0])
        model = cls(num_classes, window)
        state = {k: torch.from_numpy(np.asarray(v)) for k, v in weights.items()}
        missing, unexpected = model.load_state_dict(state, strict=False)
        missing = [k for k in missing if k not in ("input_mean", "input_std") and not k.endswith("num_batches_tracked")]
        if missing or unexpected:
            raise ValueError(f"weights do not fit HandoverCNN: missing {missing}, unexpected {unexpected}")
        model.set_normalisation(mean, std)
        return model.eval()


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
            self.layers.append((matrix, weights[f"{conv}.bias"].astype(np.float32), scale.astype(np.float32), shift.astype(np.float32)))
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
            cols = np.concatenate([padded[:, 0:steps], padded[:, 1 : steps + 1], padded[:, 2 : steps + 2]], axis=2)
            h = cols @ matrix
            h += bias
            np.maximum(h, 0.0, out=h)
            h *= scale
            h += shift
        h = h.reshape(batch, -1) @ self.dense_w + self.dense_b
        np.maximum(h, 0.0, out=h)
        return softmax(h @ self.out_w + self.out_b)

"""`HandoverCNN`, the published network, in torch (training and fine-tuning).

Layers: input normalisation (per pose feature), six Conv1D over time with
[8, 8, 8, 16, 16, 16] filters (kernel 3, same padding, ReLU, then batch norm),
a dense layer of 8 (ReLU) and an output of 2 or 3 classes (softmax is applied
by the caller / the loss). The runtime evaluates trained weights with
`policy.network_numpy.NumpyHandoverCNN`, which needs no torch.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn

from policy.keypoints import POSE_DIM
from policy.network_numpy import (  # noqa: F401  (re-exported: the network's public names live here too)
    BN_EPS,
    CONV_FILTERS,
    DENSE_UNITS,
    KERNEL_SIZE,
    STD_FLOOR,
    Architecture,
    NumpyHandoverCNN,
    normalisation_stats,
    softmax,
)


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
    ) -> HandoverCNN:
        num_classes = int(weights["out.weight"].shape[0])
        model = cls(num_classes, window)
        state = {k: torch.from_numpy(np.asarray(v)) for k, v in weights.items()}
        missing, unexpected = model.load_state_dict(state, strict=False)
        missing = [
            k
            for k in missing
            if k not in ("input_mean", "input_std") and not k.endswith("num_batches_tracked")
        ]
        if missing or unexpected:
            raise ValueError(f"weights do not fit HandoverCNN: missing {missing}, unexpected {unexpected}")
        model.set_normalisation(mean, std)
        return model.eval()

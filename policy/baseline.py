"""A simple baseline beside the CNN: multinomial logistic regression on the same windows.

The 5 x 100 window is flattened and standardised per value; weights are fitted
by full-batch L-BFGS with a small L2 penalty (deterministic, a few seconds).
Shows what the convolutional network buys over a linear read-out of the pose.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import nn

from policy.ensemble import NumpyLogistic, logistic_probabilities
from policy.model import STD_FLOOR


@dataclass
class LogisticBaseline:
    mean: np.ndarray
    std: np.ndarray
    weight: np.ndarray  # (features, classes)
    bias: np.ndarray

    @classmethod
    def fit(
        cls,
        windows: np.ndarray,
        labels: np.ndarray,
        num_classes: int,
        l2: float = 1e-4,
        iterations: int = 200,
    ) -> LogisticBaseline:
        flat = windows.reshape(len(windows), -1).astype(np.float64)
        mean, std = flat.mean(axis=0), np.maximum(flat.std(axis=0), STD_FLOOR)
        x = torch.from_numpy(((flat - mean) / std).astype(np.float32))
        y = torch.from_numpy(labels.astype(np.int64))
        linear = nn.Linear(x.shape[1], num_classes)
        nn.init.zeros_(linear.weight)
        nn.init.zeros_(linear.bias)
        optimiser = torch.optim.LBFGS(linear.parameters(), max_iter=iterations, line_search_fn="strong_wolfe")
        loss_fn = nn.CrossEntropyLoss()

        def closure() -> torch.Tensor:
            optimiser.zero_grad()
            loss = loss_fn(linear(x), y) + l2 * linear.weight.pow(2).sum()
            loss.backward()
            return loss

        optimiser.step(closure)
        return cls(mean, std, linear.weight.detach().numpy().T.copy(), linear.bias.detach().numpy().copy())

    def probabilities(self, windows: np.ndarray) -> np.ndarray:
        return logistic_probabilities(windows, self.mean, self.std, self.weight, self.bias)

    def numpy_model(self) -> NumpyLogistic:
        """The same model as plain arrays, for a bundle."""
        return NumpyLogistic(self.mean, self.std, self.weight, self.bias)

    def predict(self, windows: np.ndarray) -> np.ndarray:
        return self.probabilities(windows).argmax(axis=1)

"""Real bundles with untrained weights, for tests that need a model but not a good one."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from policy.bundle import save_bundle
from policy.labels import CLASSIFIERS, classes_of
from policy.model import HandoverCNN


def eager_bundle(path: Path, seed: int = 0) -> Path:
    """Untrained weights biased to "go": nonsense decisions at every decision point, but the whole loop runs."""
    torch.manual_seed(seed)
    classifiers = {}
    for name in CLASSIFIERS:
        weights = HandoverCNN(len(classes_of(name))).weights()
        if name != "otp":
            weights["out.bias"] = np.array([1.5, 0.0], np.float32)
        classifiers[name] = (weights, np.zeros(100), np.ones(100))
    save_bundle(path, classifiers, preset={"name": "none"}, seed=seed, training_data={"sessions": []})
    return path

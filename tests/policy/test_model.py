"""HandoverCNN: published layer layout, fast forward == textbook forward, numpy runtime copy == torch."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from policy.baseline import LogisticBaseline
from policy.model import HandoverCNN, NumpyHandoverCNN
from policy.train import TrainPreset, preset_named, train_classifier


def _randomised(num_classes: int) -> HandoverCNN:
    torch.manual_seed(3)
    model = HandoverCNN(num_classes)
    for module in model.modules():
        if isinstance(module, torch.nn.BatchNorm1d):  # non-trivial running stats and affine terms
            module.running_mean.uniform_(-1, 1)
            module.running_var.uniform_(0.5, 2)
            module.weight.data.uniform_(0.5, 1.5)
            module.bias.data.uniform_(-1, 1)
    rng = np.random.default_rng(0)
    model.set_normalisation(rng.normal(size=100), rng.uniform(0.5, 2, size=100))
    return model.eval()


def test_layers_are_the_published_ones():
    model = HandoverCNN(3)
    convs = [m for m in model.convs if isinstance(m, torch.nn.Conv1d)]
    assert [c.out_channels for c in convs] == [8, 8, 8, 16, 16, 16]
    assert all(c.kernel_size == (3,) and c.padding == "same" for c in convs)
    assert sum(isinstance(m, torch.nn.BatchNorm1d) for m in model.convs) == 6
    assert model.dense.out_features == 8 and model.out.out_features == 3
    assert model(torch.zeros(4, 5, 100)).shape == (4, 3)


@pytest.mark.parametrize("mode", ["train", "eval"])
def test_fast_forward_equals_the_textbook_conv1d_forward(mode):
    model = _randomised(2)
    model.train(mode == "train")
    x = torch.randn(16, 5, 100)
    assert torch.allclose(model(x), model.reference_forward(x), atol=1e-5)


@pytest.mark.parametrize("num_classes", [2, 3])
def test_numpy_forward_matches_torch(num_classes):
    model = _randomised(num_classes)
    x = np.random.default_rng(1).normal(size=(9, 5, 100)).astype(np.float32)
    with torch.no_grad():
        expected = torch.softmax(model(torch.from_numpy(x)), -1).numpy()
    numpy_model = NumpyHandoverCNN(model.weights(), model.input_mean.numpy(), model.input_std.numpy(), 5)
    assert np.allclose(numpy_model.probabilities(x), expected, atol=1e-5)


def _separable(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, 2, n)
    x = rng.normal(0, 0.1, size=(n, 5, 100)).astype(np.float32)
    x[:, :, 61] += np.where(labels == 0, 0.8, 0.0)[:, None]  # left_wrist y raised for class 0
    return x, labels


TINY = TrainPreset("tiny", learning_rate=3e-3, batch_size=64, max_epochs=6, patience=3)


def test_training_learns_a_clear_cue_and_is_deterministic():
    x, y = _separable(600)
    a = train_classifier(x, y, 2, TINY, seed=1)
    b = train_classifier(x, y, 2, TINY, seed=1)
    x_test, y_test = _separable(300, seed=9)
    assert np.mean(a.predict(x_test) == y_test) > 0.95
    for key, value in a.model.weights().items():
        assert np.array_equal(value, b.model.weights()[key]), key


def test_early_stopping_stops_when_validation_loss_stops_improving():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(200, 5, 100)).astype(np.float32)
    y = rng.integers(0, 2, 200)  # pure noise: validation loss cannot keep improving
    result = train_classifier(x, y, 2, TrainPreset("p", 1e-2, 32, 60, patience=2), seed=0)
    assert result.epochs < 60


def test_presets():
    paper = preset_named("paper")
    assert (paper.learning_rate, paper.batch_size, paper.patience, paper.max_epochs) == (1e-4, 8, 20, 100)
    with pytest.raises(ValueError, match="unknown preset 'slow'"):
        preset_named("slow")


def test_baseline_fits_a_linear_cue():
    x, y = _separable(400)
    x_test, y_test = _separable(200, seed=4)
    assert np.mean(LogisticBaseline.fit(x, y, 2).predict(x_test) == y_test) > 0.95

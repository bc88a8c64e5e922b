"""Training one `HandoverCNN` classifier: presets, early stopping, determinism.

`paper` is the published recipe (Adam, lr 1e-4, batch 8, early stopping on
validation loss with patience 20, at most 100 epochs). `fast` trains the same
network with large batches and a higher learning rate so a whole 5-fold CV
fits in minutes on 2 CPU cores; docs/POLICY.md compares the two.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass

import numpy as np
import torch
from torch import nn

from policy.model import HandoverCNN, normalisation_stats


@dataclass(frozen=True)
class TrainPreset:
    name: str
    learning_rate: float
    batch_size: int
    max_epochs: int
    patience: int  # epochs without a better validation loss before stopping
    validation_fraction: float = 0.1  # of the training set, held out for early stopping

    def as_dict(self) -> dict:
        return asdict(self)


PRESETS: dict[str, TrainPreset] = {
    "paper": TrainPreset("paper", learning_rate=1e-4, batch_size=8, max_epochs=100, patience=20),
    "fast": TrainPreset("fast", learning_rate=4e-3, batch_size=512, max_epochs=10, patience=3),
}


def preset_named(name: str) -> TrainPreset:
    try:
        return PRESETS[name]
    except KeyError:
        raise ValueError(f"unknown preset {name!r}; expected one of {', '.join(PRESETS)}") from None


def training_device() -> torch.device:
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


DEFAULT_THREADS = 1  # per fit: intra-op threads spin-wait and collapse on a CPU shared with other jobs


def set_torch_threads(threads: int | None = None) -> None:
    """`threads` torch threads (default DEFAULT_THREADS = 1: the tiny network gains little from more, and on
    a shared CPU extra intra-op threads spin-wait; a fast CV at load 8 took 44 s on 1 thread, 166 s on 2)."""
    torch.set_num_threads(threads or DEFAULT_THREADS)


@dataclass
class TrainedClassifier:
    model: HandoverCNN  # eval mode, on the CPU
    mean: np.ndarray
    std: np.ndarray
    epochs: int
    best_validation_loss: float
    seconds: float

    def probabilities(self, windows: np.ndarray, batch: int = 4096) -> np.ndarray:
        out = []
        with torch.inference_mode():
            for i in range(0, len(windows), batch):
                out.append(torch.softmax(self.model(torch.from_numpy(windows[i : i + batch])), -1).numpy())
        return np.concatenate(out) if out else np.zeros((0, self.model.num_classes), np.float32)

    def predict(self, windows: np.ndarray) -> np.ndarray:
        return self.probabilities(windows).argmax(axis=1)


def _split_validation(n: int, fraction: float, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    order = rng.permutation(n)
    n_val = max(1, int(round(n * fraction))) if n >= 10 else 0
    return order[n_val:], order[:n_val]


@dataclass
class FitStart:
    """Everything a fit starts from, derived from the seed alone (shared by `train_classifier` and policy.stacked)."""

    model: HandoverCNN  # initial weights, normalisation set, on the CPU
    mean: np.ndarray
    std: np.ndarray
    train_idx: np.ndarray
    val_idx: np.ndarray
    generator: torch.Generator  # draws each epoch's batch order


def start_fit(
    windows: np.ndarray, labels: np.ndarray, num_classes: int, preset: TrainPreset, seed: int
) -> FitStart:
    if len(windows) != len(labels):
        raise ValueError(f"{len(windows)} windows but {len(labels)} labels")
    if len(windows) < 2:
        raise ValueError(f"need at least 2 training samples, got {len(windows)}")
    torch.manual_seed(seed)
    rng = np.random.default_rng(seed)
    train_idx, val_idx = _split_validation(len(windows), preset.validation_fraction, rng)
    mean, std = normalisation_stats(windows[train_idx])
    model = HandoverCNN(num_classes, window=windows.shape[1])
    model.set_normalisation(mean, std)
    return FitStart(model, mean, std, train_idx, val_idx, torch.Generator().manual_seed(seed))


def train_classifier(
    windows: np.ndarray,
    labels: np.ndarray,
    num_classes: int,
    preset: TrainPreset,
    seed: int = 0,
    progress=None,
) -> TrainedClassifier:
    """Train on (n, window, 100) float32 windows; restores the weights of the best validation epoch.

    `progress`, if given, is called as progress(epoch, train_loss, validation_loss).
    """
    started = time.perf_counter()
    fit = start_fit(windows, labels, num_classes, preset, seed)
    device = training_device()
    train_idx, val_idx, mean, std, model = fit.train_idx, fit.val_idx, fit.mean, fit.std, fit.model
    model.to(device)
    x = torch.from_numpy(np.ascontiguousarray(windows, np.float32)).to(device)
    y = torch.from_numpy(labels.astype(np.int64)).to(device)
    x_train, y_train, x_val, y_val = x[train_idx], y[train_idx], x[val_idx], y[val_idx]
    # foreach: one fused update over all ~30 parameter tensors; at batch 8 the per-tensor loop dominates.
    optimiser = torch.optim.Adam(model.parameters(), lr=preset.learning_rate, foreach=True)
    loss_fn = nn.CrossEntropyLoss()
    generator = fit.generator
    best_loss, best_state, best_epoch, epoch = float("inf"), None, 0, 0
    for epoch in range(1, preset.max_epochs + 1):
        model.train()
        order = torch.randperm(len(x_train), generator=generator).to(device)
        total = 0.0
        for start in range(0, len(order), preset.batch_size):
            batch = order[start : start + preset.batch_size]
            if len(batch) < 2:  # batch norm cannot train on a single sample
                continue
            optimiser.zero_grad(set_to_none=True)
            loss = loss_fn(model(x_train[batch]), y_train[batch])
            loss.backward()
            optimiser.step()
            total += loss.item() * len(batch)
        train_loss = total / max(len(order), 1)
        val_loss = _evaluate_loss(model, x_val, y_val, loss_fn) if len(x_val) else train_loss
        if progress is not None:
            progress(epoch, train_loss, val_loss)
        if val_loss < best_loss - 1e-7:
            best_loss, best_epoch = val_loss, epoch
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        elif epoch - best_epoch >= preset.patience:
            break
    if best_state is not None:
        model.load_state_dict(best_state)
    model.to("cpu").eval()
    return TrainedClassifier(model, mean, std, epoch, best_loss, time.perf_counter() - started)


def _evaluate_loss(model: HandoverCNN, x: torch.Tensor, y: torch.Tensor, loss_fn: nn.Module) -> float:
    model.eval()
    total = 0.0
    with torch.inference_mode():
        for start in range(0, len(x), 4096):
            total += float(loss_fn(model(x[start : start + 4096]), y[start : start + 4096])) * len(
                x[start : start + 4096]
            )
    return total / len(x)

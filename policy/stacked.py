"""Train many `HandoverCNN` fits in lockstep (policy.stacked_model), each exactly as `train_classifier` would.

Every fit keeps its own everything: training set, seeded initial weights,
validation split and normalisation (`train.start_fit`), seeded batch order per
epoch, batch-norm statistics, Adam moments, early stopping and best-epoch
snapshot. What is shared is the work: at each global step every unfinished fit
takes its next batch, and all of them go through one forward, one backward and
one Adam update (Adam is elementwise, so a stacked tensor updates like its
separate rows; all fits take one step per global step, so their step counts
agree). A fit whose epoch ends validates, checks early stopping and starts its
next epoch on the following step, so fits with fewer batches per epoch simply
run through more epochs per global step. A finished fit leaves the stack.

The last batch of an epoch may be smaller than the batch size; on such a step
the fits are grouped by batch size, each group runs its own forward (gathering
its rows' parameters), and one backward and one update follow. A last batch of
one sample is skipped without a step, as `train_classifier` skips it.

Results equal `train_classifier`'s up to float rounding (batched matrix products
sum in another order; tests/policy/test_stacked.py bounds the difference).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm import tqdm

from policy.stacked_model import StackedCNN, carry_adam_state, forward, per_model_loss
from policy.train import TrainedClassifier, TrainPreset, start_fit, training_device

VALIDATION_CHUNK = 4096  # as train_classifier's validation pass
STACK_BELOW_BATCH = 64  # presets with smaller batches are dispatch-bound: the CV stacks their fits


def prefers_stacking(preset: TrainPreset) -> bool:
    return preset.batch_size < STACK_BELOW_BATCH


@dataclass
class StackJob:
    windows: np.ndarray  # (n, window, 100) float32
    labels: np.ndarray
    num_classes: int
    seed: int
    progress: Callable[[int, float, float], None] | None = None  # (epoch, train_loss, validation_loss)
    name: str = ""  # shown when the fit finishes (progress bar on)


@dataclass(eq=False)  # identity: fits are found in lists by `is`
class _Fit:
    progress: Callable[[int, float, float], None] | None
    name: str
    mean: np.ndarray
    std: np.ndarray
    offset: int  # of its training windows in the shared tensor
    n_train: int
    x_val: torch.Tensor
    y_val: torch.Tensor
    generator: torch.Generator
    batches: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), np.int64))  # (full batches, size)
    tail: np.ndarray = field(
        default_factory=lambda: np.zeros(0, np.int64)
    )  # last short batch (>= 2 samples or empty)
    position: int = 0  # next batch of the epoch; len(batches) = the tail
    epoch: int = 0
    best_loss: float = float("inf")
    best_epoch: int = 0
    best: dict[str, torch.Tensor] | None = None
    best_steps: int = 0
    result: TrainedClassifier | None = None

    @property
    def steps_per_epoch(self) -> int:
        return len(self.batches) + (1 if len(self.tail) else 0)


def train_stacked(
    jobs: Iterable[StackJob],
    preset: TrainPreset,
    progress: bool = False,
    desc: str = "stacked training",
    on_done: Callable[[int, TrainedClassifier], None] | None = None,
) -> list[TrainedClassifier]:
    """Train every job as `train_classifier(job.windows, job.labels, job.num_classes, preset, job.seed)` would.

    `jobs` is read once, in order; the trainer keeps its own copy of each training set, so a
    generator of jobs lets the caller's copies go as soon as each is read. `on_done(i, trained)`
    is called as the i-th job's fit finishes (fits finish in any order), e.g. to save partial results.
    """
    started = time.perf_counter()
    device = training_device()
    fits, models, parts = [], [], []
    offset = 0
    for job in jobs:
        start = start_fit(job.windows, job.labels, job.num_classes, preset, job.seed)
        x = np.ascontiguousarray(job.windows, np.float32)
        y = job.labels.astype(np.int64)
        parts.append((x[start.train_idx], y[start.train_idx]))
        x_val = torch.from_numpy(x[start.val_idx]).to(device)
        y_val = torch.from_numpy(y[start.val_idx]).to(device)
        name = job.name or f"fit {len(fits) + 1}"
        fits.append(
            _Fit(
                job.progress,
                name,
                start.mean,
                start.std,
                offset,
                len(start.train_idx),
                x_val,
                y_val,
                start.generator,
            )
        )
        models.append(start.model)
        offset += len(start.train_idx)
        del job, x, y
    if not fits:
        return []
    x_all = torch.from_numpy(np.concatenate([p[0] for p in parts])).to(device)
    y_all = torch.from_numpy(np.concatenate([p[1] for p in parts])).to(device)
    del parts
    trainer = _LockstepTrainer(
        fits, StackedCNN.from_models(models, device), preset, x_all, y_all, started, on_done
    )
    trainer.run(progress, desc)
    return [f.result for f in fits]  # type: ignore[misc]


class _LockstepTrainer:
    def __init__(
        self, fits: list[_Fit], stack: StackedCNN, preset: TrainPreset, x_all: torch.Tensor, y_all: torch.Tensor,
        started: float, on_done: Callable[[int, TrainedClassifier], None] | None = None,
    ):  # fmt: skip
        self.all_fits, self.on_done = list(fits), on_done
        self.fits, self.stack, self.preset = list(fits), stack, preset
        self.x_all, self.y_all, self.started = x_all, y_all, started
        self.device = x_all.device
        # foreach, as train_classifier: one fused update over the stacked tensors.
        self.optimiser = torch.optim.Adam(stack.parameters(), lr=preset.learning_rate, foreach=True)
        self.steps = 0
        # Per fit, the sum of loss * batch size over the epoch, in float64 on the device (no sync per step);
        # float32 losses summed in float64 are train_classifier's Python sums of loss.item() * len(batch).
        self.loss_sums = torch.zeros(len(fits), dtype=torch.float64, device=self.device)
        for f in self.fits:
            self._start_epoch(f)

    def run(self, progress: bool, desc: str) -> None:
        bar = tqdm(
            total=self._steps_left(),
            desc=desc,
            unit="step",
            disable=not progress,
            mininterval=2.0,
            unit_scale=True,
        )
        while self.fits:
            self._step()
            self.steps += 1
            bar.update(1)
            ending = [f for f in self.fits if f.position >= f.steps_per_epoch]
            if not ending:
                continue
            finished = [f for f in ending if self._maybe_end_epoch(f)]
            if finished:
                for f in finished:  # a line per fit, so a long run's log shows what is done
                    if progress:
                        bar.write(
                            f"{f.name}: done after {f.epoch} epochs (best validation loss {f.best_loss:.4f} at epoch {f.best_epoch})"
                        )
                self._drop(finished)
                if self.on_done is not None:
                    for f in finished:
                        self.on_done(self.all_fits.index(f), f.result)  # type: ignore[arg-type]
                bar.total = bar.n + self._steps_left()
            # The total is an upper bound (no further early stopping), so the bar's ETA is one too.
            epochs = [f.epoch for f in self.fits]
            if epochs:
                bar.set_postfix_str(
                    f"{len(self.fits)} fits training, epochs {min(epochs)}-{max(epochs)}", refresh=False
                )
        bar.close()

    def _steps_left(self) -> int:
        """Upper bound: the longest remaining fit if none stops early."""
        return max((f.steps_per_epoch * (self.preset.max_epochs - f.epoch + 1) for f in self.fits), default=0)

    def _start_epoch(self, f: _Fit) -> None:
        f.epoch += 1
        order = torch.randperm(f.n_train, generator=f.generator).numpy() + f.offset
        size = self.preset.batch_size
        full = len(order) // size
        f.batches = order[: full * size].reshape(full, size)
        tail = order[full * size :]
        f.tail = tail if len(tail) >= 2 else tail[:0]  # batch norm cannot train on a single sample
        f.position = 0

    def _step(self) -> None:
        self.stack.zero_grad()  # in place: the parameters' grads are views of one flat tensor
        at_tail = [f.position == len(f.batches) for f in self.fits]
        if not any(at_tail):
            index = np.stack([f.batches[f.position] for f in self.fits])
            losses = self._losses(self.stack.params, self.stack.buffers, index)
            losses.sum().backward()
            self._record(None, losses, index.shape[1])
        else:
            self._grouped_step(at_tail)
        self.optimiser.step()
        for f in self.fits:
            f.position += 1

    def _grouped_step(self, at_tail: list[bool]) -> None:
        """Fits whose batches differ in size: one forward per size, each on its rows' gathered parameters."""
        groups: dict[int, list[int]] = {}
        for row, (f, tail) in enumerate(zip(self.fits, at_tail)):
            groups.setdefault(len(f.tail) if tail else self.preset.batch_size, []).append(row)
        total = None
        for size, rows in groups.items():
            rows_t = torch.as_tensor(rows, dtype=torch.long, device=self.device)
            params, buffers = self.stack.gathered(rows_t)
            index = np.stack(
                [
                    self.fits[r].tail if at_tail[r] else self.fits[r].batches[self.fits[r].position]
                    for r in rows
                ]
            )
            losses = self._losses(params, buffers, index)
            with torch.no_grad():  # the forward updated the copies' running stats
                for name, value in buffers.items():
                    self.stack.buffers[name][rows_t] = value
            self._record(rows, losses, size)
            total = losses.sum() if total is None else total + losses.sum()
        total.backward()  # type: ignore[union-attr]

    def _losses(self, params: dict, buffers: dict, index: np.ndarray) -> torch.Tensor:
        index_t = torch.from_numpy(index).to(self.device)
        return per_model_loss(
            forward(params, buffers, self.x_all[index_t], training=True), self.y_all[index_t]
        )

    def _record(self, rows: list[int] | None, losses: torch.Tensor, size: int) -> None:
        added = losses.detach().double() * size
        if rows is None:
            self.loss_sums += added
        else:
            self.loss_sums[torch.as_tensor(rows, dtype=torch.long, device=self.device)] += added

    def _maybe_end_epoch(self, f: _Fit) -> bool:
        """After a step: end the fit's epoch if it has no batch left; True if the fit is finished."""
        if f.position < f.steps_per_epoch:
            return False
        row = self.fits.index(f)
        train_loss = float(self.loss_sums[row]) / max(f.n_train, 1)
        self.loss_sums[row] = 0.0
        val_loss = self._validation_loss(row, f) if len(f.x_val) else train_loss
        if f.progress is not None:
            f.progress(f.epoch, train_loss, val_loss)
        stop = f.epoch >= self.preset.max_epochs
        if val_loss < f.best_loss - 1e-7:
            f.best_loss, f.best_epoch = val_loss, f.epoch
            f.best, f.best_steps = self.stack.snapshot(row), self.steps
        elif f.epoch - f.best_epoch >= self.preset.patience:
            stop = True
        if stop:
            model = self.stack.model(row, f.best, f.best_steps if f.best is not None else self.steps)
            f.result = TrainedClassifier(
                model, f.mean, f.std, f.epoch, f.best_loss, time.perf_counter() - self.started
            )
            return True
        self._start_epoch(f)
        return False

    def _validation_loss(self, row: int, f: _Fit) -> float:
        params, buffers = self.stack.row_view(row)
        total = 0.0
        with torch.inference_mode():
            for start in range(0, len(f.x_val), VALIDATION_CHUNK):
                x = f.x_val[start : start + VALIDATION_CHUNK]
                logits = forward(params, buffers, x.unsqueeze(0), training=False)
                total += float(
                    per_model_loss(logits, f.y_val[start : start + VALIDATION_CHUNK].unsqueeze(0))[0]
                ) * len(x)
        return total / len(f.x_val)

    def _drop(self, finished: list[_Fit]) -> None:
        keep = [row for row, f in enumerate(self.fits) if f not in finished]
        self.fits = [self.fits[row] for row in keep]
        if not keep:
            return
        self.loss_sums = self.loss_sums[torch.as_tensor(keep, dtype=torch.long, device=self.device)]
        stack = self.stack.select(keep)
        optimiser = torch.optim.Adam(stack.parameters(), lr=self.preset.learning_rate, foreach=True)
        carry_adam_state(self.optimiser, self.stack, optimiser, stack, keep)
        self.stack, self.optimiser = stack, optimiser

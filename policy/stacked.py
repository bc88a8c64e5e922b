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

A step is `stacked_model.forward_backward` (the backward written out, no autograd)
and one fused Adam kernel (`FlatAdam`); runs of full-batch steps gather their
batches in one indexing op and check nothing per step. On a CPU, full steps of
batches under NUMPY_BELOW_BATCH (the paper preset's 8) run as
`stacked_numpy.NumpyStep`, the same step in numpy on the same memory (a paper
step of 5 fits: ~1.3 ms -> ~0.7 ms CPU, docs/BENCHMARKS.md). With 2 cores the fits are
split into two stacks of about equal time, the second in a forked process
(`train_stacked(workers=...)`, policy.stacked_processes).
"""

from __future__ import annotations

import os
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm import tqdm

from policy.stacked_model import FlatAdam, StackedCNN, forward, forward_backward, per_model_loss
from policy.stacked_numpy import NumpyStep
from policy.stacked_processes import split_for_workers, train_in_two
from policy.train import TrainedClassifier, TrainPreset, start_fit, training_device

VALIDATION_CHUNK = 4096  # as train_classifier's validation pass
GATHER_WINDOWS = 8192  # full steps are gathered from the training windows in chunks of about this many
STACK_BELOW_BATCH = 64  # presets with smaller batches are dispatch-bound: the CV stacks their fits
NUMPY_BELOW_BATCH = 64  # on a CPU, full steps of smaller batches run as `NumpyStep` (less overhead per op)


def prefers_stacking(preset: TrainPreset) -> bool:
    """`train`'s default (policy.fit): stacked for small-batch presets only."""
    return preset.batch_size < STACK_BELOW_BATCH


def cv_prefers_stacking(preset: TrainPreset) -> bool:
    """The CV's default trainer: stacked for small-batch presets, and for every preset when the stack can
    use two processes (`default_workers()`): a fast CV of 20 x 60 min on 2 idle cores took 239 s fold by
    fold, 157 s stacked (docs/BENCHMARKS.md). `cv --trainer separate` keeps fold by fold."""
    return prefers_stacking(preset) or default_workers() >= 2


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


def default_workers() -> int:
    """Processes a stacked run uses: 2 on a machine with 2 or more cores (one torch thread each), called
    from the main thread (a server's worker thread trains in one process: forking a process whose other
    threads may hold locks is not safe)."""
    if threading.current_thread() is not threading.main_thread():
        return 1
    return min(2, os.cpu_count() or 1)


def train_stacked(
    jobs: Iterable[StackJob],
    preset: TrainPreset,
    progress: bool = False,
    desc: str = "stacked training",
    on_done: Callable[[int, TrainedClassifier], None] | None = None,
    workers: int | None = None,
) -> list[TrainedClassifier]:
    """Train every job as `train_classifier(job.windows, job.labels, job.num_classes, preset, job.seed)` would.

    `jobs` is read once, in order; the trainer keeps its own copy of each training set, so a
    generator of jobs lets the caller's copies go as soon as each is read (with one worker).
    `on_done(i, trained)` is called as the i-th job's fit finishes (fits finish in any order), e.g. to
    save partial results. `workers` (default `default_workers()`): with 2, the jobs are split into two
    stacks of about equal time (`split_for_workers`) and the second trains in a forked process; each
    fit is the same either way. Jobs with a `progress` callback stay in this process.
    """
    workers = default_workers() if workers is None else workers
    if workers < 2:
        return _train_here(jobs, preset, progress, desc, on_done)
    jobs = list(jobs)
    here, there = split_for_workers(jobs, preset)
    if not there:
        return _train_here(jobs, preset, progress, desc, on_done)
    return train_in_two(jobs, here, there, preset, progress, desc, on_done, _train_here)


def _train_here(
    jobs: Iterable[StackJob],
    preset: TrainPreset,
    progress: bool,
    desc: str,
    on_done: Callable[[int, TrainedClassifier], None] | None = None,
    poll: Callable[[], None] | None = None,
) -> list[TrainedClassifier]:
    started = time.perf_counter()
    device = training_device()
    fits, models, parts = [], [], []
    offset = 0
    for job in jobs:
        start = start_fit(job.windows, job.labels, job.num_classes, preset, job.seed)
        x = np.ascontiguousarray(job.windows, np.float32)
        y = job.labels.astype(np.int64)
        # Normalised once here instead of in every step: the same elementwise float32 ops, the same values.
        x_train = (torch.from_numpy(x[start.train_idx]) - start.model.input_mean) / start.model.input_std
        parts.append((x_train, torch.from_numpy(y[start.train_idx])))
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
        del job, x, y, x_train
    if not fits:
        return []
    x_all = torch.cat([p[0] for p in parts]).to(device)
    y_all = torch.cat([p[1] for p in parts]).to(device)
    del parts
    trainer = _LockstepTrainer(
        fits, StackedCNN.from_models(models, device), preset, x_all, y_all, started, on_done, poll
    )
    # Subnormal floats (below 1.2e-38: the Adam moments of parameters whose gradient has been 0 for
    # thousands of steps) cost the CPU ~25x per op: a paper CV's step slowed from 0.62 to 0.89 ms
    # as they appeared. Flushed to zero while the stack trains (this thread's FTZ/DAZ flags, which
    # numpy's ops obey too); results change only where a value is below 1.2e-38.
    flushing = torch.set_flush_denormal(True)
    try:
        trainer.run(progress, desc)
    finally:
        if flushing:
            torch.set_flush_denormal(False)
    return [f.result for f in fits]  # type: ignore[misc]


class _LockstepTrainer:
    def __init__(
        self,
        fits: list[_Fit],
        stack: StackedCNN,
        preset: TrainPreset,
        x_all: torch.Tensor,
        y_all: torch.Tensor,
        started: float,
        on_done: Callable[[int, TrainedClassifier], None] | None = None,
        poll: Callable[[], None] | None = None,
    ):
        self.all_fits, self.on_done, self.poll = list(fits), on_done, poll
        self.fits, self.stack, self.preset = list(fits), stack, preset
        self.x_all, self.y_all, self.started = x_all, y_all, started
        self.device = x_all.device
        self.optimiser = FlatAdam(stack, preset.learning_rate)
        self.workspace: dict = {}  # im2col buffers, reused step after step
        self.numpy_step = self._numpy_step()
        self.steps = 0
        # Per fit, the sum of loss * batch size over the epoch, in float64 on the device (no sync per step);
        # float32 losses summed in float64 are train_classifier's Python sums of loss.item() * len(batch).
        self.loss_sums = torch.zeros(len(fits), dtype=torch.float64, device=self.device)
        for f in self.fits:
            self._start_epoch(f)

    def _numpy_step(self) -> NumpyStep | None:
        if self.device.type != "cpu" or self.preset.batch_size >= NUMPY_BELOW_BATCH:
            return None
        return NumpyStep(self.stack, self.preset.batch_size)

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
            # Every fit is inside its epoch here; the next `full` steps are full batches for all of them.
            full = min(len(f.batches) - f.position for f in self.fits)
            if full:
                self._full_steps(full, bar)
            else:
                self._step()
                self.steps += 1
                bar.update(1)
            ending = [f for f in self.fits if f.position >= f.steps_per_epoch]
            if not ending:
                continue
            if self.poll is not None:  # e.g. results of a second process, between epochs
                self.poll()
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

    def _full_steps(self, count: int, bar: tqdm) -> None:
        """`count` steps in which every fit takes a full batch: no per-step Python beyond the step itself."""
        index = torch.from_numpy(np.stack([f.batches[f.position : f.position + count] for f in self.fits], 1))
        params, buffers, grad = self.stack.params, self.stack.buffers, self.stack.flat.grad
        size = float(self.preset.batch_size)
        per_chunk = max(1, GATHER_WINDOWS // (len(self.fits) * self.preset.batch_size))
        for start in range(0, count, per_chunk):
            chunk = index[start : start + per_chunk].to(self.device)
            if self.numpy_step is not None:  # the same step on numpy views of the same tensors
                # numpy's gather of the chunk's windows: ~12 us a step against torch indexing's ~35 us
                xs, ys = self.x_all.numpy()[chunk.numpy()], self.y_all.numpy()[chunk.numpy()]
                sums, step = self.loss_sums.numpy(), self.numpy_step
                for x, y in zip(xs, ys):
                    sums += step(x, y) * size  # float32 losses, float64 sums
                    self.optimiser.step()
            else:
                xs, ys = self.x_all[chunk], self.y_all[chunk]  # (steps, K, batch, ...)
                for x, y in zip(xs, ys):
                    losses, _ = forward_backward(
                        params, buffers, x, y, grad, self.workspace, normalised=True
                    )  # overwrites the grads
                    self.optimiser.step()
                    self.loss_sums.add_(losses, alpha=size)
            self.steps += len(chunk)
            bar.update(len(chunk))
        for f in self.fits:
            f.position += count

    def _step(self) -> None:
        """One step in which some fit takes its epoch's last, shorter batch."""
        self._grouped_step([f.position == len(f.batches) for f in self.fits])
        self.optimiser.step()
        for f in self.fits:
            f.position += 1

    def _grouped_step(self, at_tail: list[bool]) -> None:
        """Fits whose batches differ in size: one forward and backward per size, on its rows' parameters."""
        groups: dict[int, list[int]] = {}
        for row, (f, tail) in enumerate(zip(self.fits, at_tail)):
            groups.setdefault(len(f.tail) if tail else self.preset.batch_size, []).append(row)
        for size, rows in groups.items():
            rows_t = torch.as_tensor(rows, dtype=torch.long, device=self.device)
            params, buffers = self.stack.gathered(rows_t)
            index = np.stack(
                [
                    self.fits[r].tail if at_tail[r] else self.fits[r].batches[self.fits[r].position]
                    for r in rows
                ]
            )
            index_t = torch.from_numpy(index).to(self.device)
            x, y = self.x_all[index_t], self.y_all[index_t]
            losses, grads = forward_backward(params, buffers, x, y, normalised=True)
            with torch.no_grad():  # the forward updated the copies' running stats
                for name, value in buffers.items():
                    self.stack.buffers[name][rows_t] = value
                for name, value in zip(params, grads):
                    self.stack.grads[name][rows_t] = value
            self._record(rows, losses, size)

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
        self.optimiser = self.optimiser.select(keep, stack)
        self.stack, self.workspace = stack, {}
        self.numpy_step = self._numpy_step()

"""The stacked step without autograd computes what autograd computes on each `HandoverCNN` alone.

`forward_backward` (torch) and `NumpyStep` (numpy, the trainer's full-batch step on a CPU at small
batches) write the backward pass out by hand; these tests hold both to autograd's gradients of `nn.CrossEntropyLoss` on separate `HandoverCNN`s (the per-fit step of
`train_classifier`), and `FlatAdam` to `torch.optim.Adam`'s update. Tolerances are float32
rounding of sums of at most a few hundred terms (relative 1e-4 of the largest gradient of a
tensor), not one machine's rounding: no check depends on an exact bit pattern.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from policy.model import HandoverCNN
from policy.stacked import StackJob, train_stacked
from policy.stacked_model import FlatAdam, StackedCNN, forward, forward_backward, per_model_loss
from policy.stacked_numpy import NumpyStep
from policy.stacked_processes import split_for_workers
from policy.train import TrainPreset, train_classifier

BATCH = 8


def _torch_step(stack: StackedCNN, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    losses, _ = forward_backward(stack.params, stack.buffers, x, y, stack.flat.grad)
    return losses


def _numpy_step(stack: StackedCNN, x: torch.Tensor, y: torch.Tensor) -> torch.Tensor:
    normalised = (x - stack.buffers["input_mean"]) / stack.buffers["input_std"]  # as the trainer's windows
    return torch.from_numpy(NumpyStep(stack, x.shape[1])(normalised.numpy(), y.numpy()))


STEPS = pytest.mark.parametrize("step", [_torch_step, _numpy_step], ids=["forward_backward", "numpy"])


def _models_and_batches(seed: int = 0):
    """Three fits (2 and 3 classes) with their own normalisation and a well-scaled batch each."""
    torch.manual_seed(seed)
    models = [HandoverCNN(n) for n in (2, 3, 3)]
    generator = torch.Generator().manual_seed(seed)
    xs, ys = [], []
    for m in models:
        mean, std = torch.randn(100, generator=generator), torch.rand(100, generator=generator) + 0.5
        m.set_normalisation(mean.numpy(), std.numpy())
        xs.append(mean + std * torch.randn(BATCH, 5, 100, generator=generator))
        ys.append(torch.randint(0, m.num_classes, (BATCH,), generator=generator))
    return models, torch.stack(xs), torch.stack(ys)


def _autograd_step(model: HandoverCNN, x: torch.Tensor, y: torch.Tensor) -> tuple[float, StackedCNN]:
    """train_classifier's step on one model: its loss, and its gradients laid out as a one-model stack."""
    model.train()
    model.zero_grad()
    loss = nn.CrossEntropyLoss()(model(x), y)
    loss.backward()
    grads = HandoverCNN(model.num_classes)
    with torch.no_grad():
        for p, q in zip(grads.parameters(), model.parameters()):
            p.copy_(q.grad)
    width = 3
    layout = StackedCNN.from_models([grads], torch.device("cpu"))
    if model.num_classes < width:  # the stack pads the output layer to 3 classes with zeros
        layout = StackedCNN.from_models([grads, HandoverCNN(width)], torch.device("cpu")).select([0])
    return float(loss.detach()), layout


def _close(a: torch.Tensor, b: torch.Tensor) -> bool:
    scale = float(b.abs().max()) or 1.0
    return bool(torch.allclose(a, b, rtol=1e-4, atol=1e-4 * scale))


@STEPS
def test_the_step_gives_autograds_gradients_and_running_stats_for_every_fit(step):
    models, x, y = _models_and_batches()
    stack = StackedCNN.from_models(models, torch.device("cpu"))
    stack.flat.grad.fill_(float("nan"))  # every gradient must be written
    losses = step(stack, x, y)
    assert not torch.isnan(stack.flat.grad).any()
    for row, model in enumerate(models):
        loss, reference = _autograd_step(model, x[row], y[row])
        assert float(losses[row]) == pytest.approx(loss, rel=1e-5)
        for name, g in reference.params.items():
            assert _close(stack.grads[name][row], g[0]), (row, name)
        model_state = StackedCNN.from_models([model], torch.device("cpu")).buffers
        for name, value in stack.buffers.items():
            if "running" in name:  # batch norm's running statistics after one training batch
                assert torch.allclose(value[row], model_state[name][0], rtol=1e-5, atol=1e-6), (row, name)


def test_forward_backward_returns_the_same_gradients_with_a_workspace_and_normalised_input():
    models, x, y = _models_and_batches(1)
    plain = StackedCNN.from_models(models, torch.device("cpu"))
    _, expected = forward_backward(plain.params, plain.buffers, x, y)
    stack = StackedCNN.from_models(models, torch.device("cpu"))
    normalised = (x - stack.buffers["input_mean"]) / stack.buffers["input_std"]
    workspace: dict = {}
    for _ in range(2):  # the second call reuses the im2col buffers
        _, got = forward_backward(
            stack.params, stack.buffers, normalised, y, None, workspace, normalised=True
        )
    assert len(workspace) == 6
    for a, b in zip(got, expected):
        assert _close(a, b)


def test_training_forward_of_forward_backward_is_the_forward_of_the_stack():
    models, x, y = _models_and_batches(2)
    a, b = (StackedCNN.from_models(models, torch.device("cpu")) for _ in range(2))
    losses, _ = forward_backward(a.params, a.buffers, x, y)
    with torch.no_grad():
        expected = per_model_loss(forward(b.params, b.buffers, x, training=True), y)
    assert torch.allclose(losses, expected, rtol=1e-6, atol=0)


@STEPS
def test_two_steps_and_flat_adam_are_torch_adams_steps_on_each_fit(step):
    # Adam's first step moves every weight by lr * g / (|g| + eps): +-lr wherever |g| >> eps, so
    # gradients that agree to rounding give updates that agree to rounding.
    lr = 1e-3
    models, x, y = _models_and_batches(3)
    stack = StackedCNN.from_models(models, torch.device("cpu"))
    optimiser = FlatAdam(stack, lr)
    numpy_step = NumpyStep(stack, BATCH)  # one step object for both steps, as in the trainer
    normalised = ((x - stack.buffers["input_mean"]) / stack.buffers["input_std"]).numpy()
    for _ in range(2):
        if step is _numpy_step:
            numpy_step(normalised, y.numpy())
        else:
            step(stack, x, y)
        optimiser.step()
    for row, model in enumerate(models):
        reference = torch.optim.Adam(model.parameters(), lr=lr, foreach=True)
        for _ in range(2):
            _autograd_step(model, x[row], y[row])
            reference.step()
        alone = StackedCNN.from_models([model, HandoverCNN(3)], torch.device("cpu"))
        for name, value in stack.params.items():
            assert torch.allclose(value[row], alone.params[name][0], rtol=0, atol=lr * 1e-2), (row, name)


def _cue_job(n: int, num_classes: int, seed: int) -> StackJob:
    rng = np.random.default_rng(seed)
    labels = rng.integers(0, num_classes, n)
    x = rng.normal(0, 1, size=(n, 5, 100)).astype(np.float32)
    x[:, :, 61] += 0.7 * labels[:, None]
    return StackJob(x, labels, num_classes, seed)


PRESET = TrainPreset("small-batch", learning_rate=3e-3, batch_size=8, max_epochs=3, patience=2)


def test_two_processes_train_each_fit_as_one_does():
    jobs = [_cue_job(n, c, s) for n, c, s in [(160, 2, 1), (90, 3, 2), (60, 2, 3), (33, 3, 4)]]
    here, there = split_for_workers(jobs, PRESET)
    assert here and there and sorted(here + there) == [0, 1, 2, 3]
    finished: list[int] = []
    two = train_stacked(jobs, PRESET, workers=2, on_done=lambda i, _: finished.append(i))
    one = train_stacked(jobs, PRESET, workers=1)
    assert sorted(finished) == [0, 1, 2, 3]
    for a, b, job in zip(two, one, jobs):
        assert a.epochs == b.epochs and a.model.num_classes == job.num_classes
        for key, value in a.model.weights().items():
            assert np.allclose(value, b.model.weights()[key], rtol=0, atol=1e-6), key
    alone = train_classifier(jobs[3].windows, jobs[3].labels, 3, PRESET, seed=4)
    assert np.allclose(two[3].probabilities(jobs[3].windows), alone.probabilities(jobs[3].windows), atol=1e-5)


def test_split_keeps_the_longest_fits_in_one_stack_and_callbacks_in_this_process():
    long_fits = [_cue_job(4000, 3, s) for s in range(3)]
    short_fits = [_cue_job(1000, 2, s) for s in range(6)]
    here, there = split_for_workers([*short_fits, *long_fits], PRESET)
    assert sorted(here) == [6, 7, 8] and sorted(there) == [0, 1, 2, 3, 4, 5]
    short_fits[0].progress = lambda *args: None
    here, there = split_for_workers([*short_fits, *long_fits], PRESET)
    assert 0 in here


def test_an_error_in_the_second_process_is_raised_here_as_it_would_be_in_one():
    jobs = [_cue_job(200, 2, 1), _cue_job(150, 2, 2), _cue_job(1, 2, 3)]
    with pytest.raises(ValueError, match="need at least 2 training samples, got 1"):
        train_stacked(jobs, PRESET, workers=1)
    with pytest.raises(ValueError, match="need at least 2 training samples, got 1"):
        train_stacked(jobs, PRESET, workers=2)


def test_a_worker_thread_trains_in_one_process():
    import threading

    from policy.stacked import default_workers

    seen: list[int] = []
    thread = threading.Thread(target=lambda: seen.append(default_workers()))
    thread.start()
    thread.join()
    assert seen == [1]


def test_the_trainer_takes_its_full_small_batch_steps_in_numpy_and_large_ones_in_torch(monkeypatch):
    import policy.stacked as stacked

    calls = {"numpy": 0, "torch": 0}

    class CountingStep(NumpyStep):
        def __call__(self, x, labels):
            calls["numpy"] += 1
            return super().__call__(x, labels)

    def counting_forward_backward(*args, **kwargs):
        calls["torch"] += 1
        return forward_backward(*args, **kwargs)

    monkeypatch.setattr(stacked, "NumpyStep", CountingStep)
    monkeypatch.setattr(stacked, "forward_backward", counting_forward_backward)
    jobs = [_cue_job(n, c, s) for n, c, s in [(160, 2, 1), (90, 3, 2)]]  # 144 and 81 training windows
    train_stacked(jobs, PRESET, workers=1)
    # 81 windows are 10 full batches and a last one of 1 (skipped), 144 are 18 full batches: every
    # step of the 3 epochs is full, the one-fit steps after the shorter fit's end included.
    assert calls == {"numpy": 3 * 18, "torch": 0}
    calls.update(numpy=0, torch=0)
    large = TrainPreset("large-batch", learning_rate=3e-3, batch_size=64, max_epochs=1, patience=2)
    train_stacked(jobs, large, workers=1)
    assert calls["numpy"] == 0 and calls["torch"] > 0


def test_the_trainer_flushes_subnormal_floats_while_it_trains_and_not_after():
    # Subnormals cost ~25x per op (Adam's moments of long-dead parameters); the stack trains with
    # them flushed to zero, numpy's ops included, and leaves the thread's flags as it found them.
    subnormal = np.array([1e-39], np.float32)
    seen: list[float] = []
    job = _cue_job(60, 2, 1)
    job.progress = lambda *args: seen.append(float((subnormal * np.float32(1.0))[0]))
    train_stacked([job], PRESET, workers=1)
    assert seen and all(value == 0.0 for value in seen)
    assert float((subnormal * np.float32(1.0))[0]) == pytest.approx(1e-39, rel=1e-3)

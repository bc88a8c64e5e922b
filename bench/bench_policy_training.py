"""Training time of the 5-fold participant CV, all four classifiers, for a preset.

    .venv/bin/python bench/bench_policy_training.py DATA... --preset fast
    .venv/bin/python bench/bench_policy_training.py DATA... --preset paper --folds 1 --max-epochs 2

DATA are FACT files or folders (e.g. `handover-console synth --out /tmp/hc_data/synth20`).
With `--folds N` only the first N folds run and the full CV time is extrapolated (x 5 / N);
with `--max-epochs E` each fit is capped at E epochs and the time per epoch is reported with
the full-CV time for 21 epochs (the fewest early stopping allows with patience 20) and 100
epochs (the cap) for the paper preset. Extrapolated figures are named `..._extrapolated`.
`--trainer stacked|separate` forces how the CV trains (default: as `cv`, policy.stacked.cv_prefers_stacking).

    .venv/bin/python bench/bench_policy_training.py DATA... --preset paper --compare-epochs 1

trains all 20 fits of the participant CV for that many epochs in one stack, then the first
fold's 4 fits one by one (`train_classifier`), in the same run, and prints the seconds per
epoch per fit of both.

    .venv/bin/python bench/bench_policy_training.py --step 1 5 20

times one stacked paper-preset step (batch 8, 3 classes) of K fits on random windows, as the
trainer ran it before issue 14 (autograd over the stack's parameters + `torch.optim.Adam`,
foreach), with the backward written out in torch (`forward_backward` + `FlatAdam`) and in numpy
(`NumpyStep` + `FlatAdam`, what the trainer runs now), alternating, best of 5 x 500 steps of CPU
time each (the process's own: what a free core would take). No DATA needed.
Every figure also gives CPU seconds including a second training process (`--workers`).
"""

from __future__ import annotations

import argparse
import dataclasses
import resource
import time

import torch

from policy.cv import cross_validate, prepare_fold
from policy.dataset import PolicyData
from policy.folds import NUM_FOLDS, Scheme
from policy.labels import CLASSIFIERS
from policy.model import HandoverCNN
from policy.stacked import StackJob, cv_prefers_stacking, train_stacked
from policy.stacked_model import FlatAdam, StackedCNN, forward, forward_backward, per_model_loss
from policy.stacked_numpy import NumpyStep
from policy.train import preset_named, set_torch_threads, train_classifier


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", nargs="*")
    parser.add_argument("--step", type=int, nargs="+", metavar="K", help="time one stacked step of K fits")
    parser.add_argument("--workers", type=int, help="stacked training processes (default: 2 on 2+ cores)")
    parser.add_argument("--preset", choices=("fast", "paper"), default="fast")
    parser.add_argument(
        "--folds", type=int, default=NUM_FOLDS, help="run only the first N folds and extrapolate"
    )
    parser.add_argument(
        "--max-epochs", type=int, help="cap the epochs of every fit and extrapolate per epoch"
    )
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument(
        "--classifier", action="append", choices=CLASSIFIERS, help="only these (default: all four)"
    )
    parser.add_argument("--trainer", choices=("auto", "stacked", "separate"), default="auto")
    parser.add_argument(
        "--compare-epochs", type=int, metavar="E", help="stacked vs separate, E epochs per fit (see above)"
    )
    args = parser.parse_args()
    if args.step:
        set_torch_threads(args.threads)
        for models in args.step:
            time_one_step(models)
        return
    if not args.data:
        parser.error("DATA is needed unless --step is given")
    preset = preset_named(args.preset)
    if args.max_epochs:
        preset = dataclasses.replace(preset, max_epochs=args.max_epochs)
    data = PolicyData.load(args.data, progress=False)
    if args.compare_epochs:
        compare_stacked_with_separate(data, args.preset, args.compare_epochs, args.threads)
        return
    started, cpu_started = time.perf_counter(), _cpu_seconds()
    classifiers = args.classifier or list(CLASSIFIERS)
    stacked = {"auto": cv_prefers_stacking(preset), "stacked": True, "separate": False}[args.trainer]
    result = cross_validate(
        data,
        "participant",
        preset,
        folds=range(args.folds),
        threads=args.threads,
        classifiers=classifiers,
        progress=True,
        stacked=stacked,
        workers=args.workers,
    )
    wall, cpu = time.perf_counter() - started, _cpu_seconds() - cpu_started
    scale = NUM_FOLDS / args.folds
    name = f"policy_cv_participant_{args.preset}"
    print(
        f"# {len(data.names)} sessions, fingerprint {data.fingerprint}, {args.folds} fold(s) run, {args.threads} thread(s)"
    )
    if stacked:  # the fits shared one stack: per-fit seconds are not separable, the wall time is the figure
        capped = f"_{args.max_epochs}_epochs" if args.max_epochs else ""
        extrapolated = "" if args.folds == NUM_FOLDS else "_extrapolated"
        print(
            f"BENCH {name}_stacked_full_cv{capped}_wall_seconds{extrapolated} {wall * NUM_FOLDS / args.folds:.0f} s"
        )
        print(
            f"BENCH {name}_stacked_full_cv{capped}_cpu_seconds{extrapolated} {cpu * NUM_FOLDS / args.folds:.0f} s"
        )
        for classifier in classifiers:
            score = result.scores[classifier]
            print(f"# {classifier}: epochs per fold {score.fold_epochs}, accuracy {score.fold_accuracies}")
        return
    for classifier in classifiers:
        score = result.scores[classifier]
        seconds, epochs = sum(score.fold_seconds), sum(score.fold_epochs)
        print(f"BENCH {name}_{classifier}_train_seconds_per_fold {seconds / args.folds:.1f} s")
        print(f"BENCH {name}_{classifier}_seconds_per_epoch {seconds / max(epochs, 1):.2f} s")
        print(f"# {classifier}: epochs per fold {score.fold_epochs}, accuracy {score.fold_accuracies}")
    per_epoch = sum(sum(s.fold_seconds) / max(sum(s.fold_epochs), 1) for s in result.scores.values())
    suffix = "" if args.folds == NUM_FOLDS and not args.max_epochs else "_extrapolated"
    if len(classifiers) < len(CLASSIFIERS):
        suffix += "_" + "_".join(classifiers)
    if args.max_epochs:
        for epochs in (21, preset_named(args.preset).max_epochs):
            print(
                f"BENCH {name}_full_cv_{epochs}_epochs_seconds{suffix} {per_epoch * epochs * NUM_FOLDS:.0f} s"
            )
    else:
        print(f"BENCH {name}_full_cv_wall_seconds{suffix} {wall * scale:.0f} s")


def _cpu_seconds() -> float:
    """CPU time of this process and of its finished children (the stacked trainer's second process)."""
    own, children = resource.getrusage(resource.RUSAGE_SELF), resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def time_one_step(models: int, batch: int = 8, repeats: int = 5, steps: int = 500) -> None:
    torch.manual_seed(0)
    x, y = torch.randn(models, batch, 5, 100), torch.randint(0, 3, (models, batch))

    def stack() -> StackedCNN:
        return StackedCNN.from_models([HandoverCNN(3) for _ in range(models)], torch.device("cpu"))

    before = stack()
    leaves = {k: v.clone().requires_grad_() for k, v in before.params.items()}
    adam = torch.optim.Adam(leaves.values(), lr=1e-4, foreach=True)

    def autograd_step() -> None:  # the trainer's step before issue 14
        adam.zero_grad(set_to_none=False)
        per_model_loss(forward(leaves, before.buffers, x, training=True), y).sum().backward()
        adam.step()

    after, workspace = stack(), {}
    flat_adam = FlatAdam(after, lr=1e-4)

    def fused_step() -> None:
        forward_backward(after.params, after.buffers, x, y, after.flat.grad, workspace)
        flat_adam.step()

    in_numpy = stack()
    numpy_step, numpy_adam = NumpyStep(in_numpy, batch), FlatAdam(in_numpy, lr=1e-4)
    x_numpy, y_numpy = x.numpy(), y.numpy()

    def numpy_step_and_adam() -> None:
        numpy_step(x_numpy, y_numpy)
        numpy_adam.step()

    steps_by_name = {"autograd": autograd_step, "forward_backward": fused_step, "numpy": numpy_step_and_adam}
    best = dict.fromkeys(steps_by_name, float("inf"))
    for _ in range(repeats):
        for name, step in steps_by_name.items():
            for _ in range(20):
                step()
            cpu = time.process_time()
            for _ in range(steps):
                step()
            best[name] = min(best[name], (time.process_time() - cpu) / steps)
    for name, seconds in best.items():
        print(f"BENCH policy_train_paper_step_{models}fits_{name}_cpu_ms {seconds * 1e3:.3f} ms")
    for name in ("forward_backward", "numpy"):
        print(
            f"BENCH policy_train_paper_step_{models}fits_{name}_speedup {best['autograd'] / best[name]:.2f} x"
        )
    print(
        f"BENCH policy_train_paper_step_{models}fits_numpy_over_forward_backward "
        f"{best['forward_backward'] / best['numpy']:.2f} x"
    )


def compare_stacked_with_separate(data: PolicyData, preset_name: str, epochs: int, threads: int) -> None:
    # Patience beyond the cap: every fit runs exactly `epochs` epochs in both trainers.
    preset = dataclasses.replace(preset_named(preset_name), max_epochs=epochs, patience=epochs + 1)
    set_torch_threads(threads)
    folds = [(c, f) for c in CLASSIFIERS for f in range(NUM_FOLDS)]
    sets = {(c, f): prepare_fold(data, Scheme.PARTICIPANT, c, f, seed=0) for c, f in folds}
    jobs = [StackJob(s.x_train, s.y_train, s.num_classes, seed=f) for (c, f), s in sets.items()]
    # CPU seconds as well as wall: on a machine shared with other jobs, the process's own CPU time
    # is what the same work would take on a free core (both trainers use one thread).
    started, cpu_started = time.perf_counter(), time.process_time()
    stacked = train_stacked(jobs, preset, progress=True, desc=f"{len(jobs)} fits stacked", workers=1)
    wall, cpu = time.perf_counter() - started, time.process_time() - cpu_started
    name = f"policy_train_{preset_name}"
    model_epochs = sum(r.epochs for r in stacked)
    print(
        f"# {len(jobs)} fits (participant CV, 4 classifiers x 5 folds), {epochs} epoch(s) each, {threads} thread(s)"
    )
    print(f"BENCH {name}_stacked_{len(jobs)}fits_wall_seconds {wall:.1f} s")
    print(f"BENCH {name}_stacked_{len(jobs)}fits_cpu_seconds {cpu:.1f} s")
    print(
        f"BENCH {name}_stacked_seconds_per_epoch_per_fit {wall / model_epochs:.2f} s (cpu {cpu / model_epochs:.2f} s)"
    )
    separate_wall: list[float] = []
    separate_cpu: list[float] = []
    for classifier in CLASSIFIERS:
        s = sets[(classifier, 0)]
        started, cpu_started = time.perf_counter(), time.process_time()
        alone = train_classifier(s.x_train, s.y_train, s.num_classes, preset, seed=0)
        separate_wall.append((time.perf_counter() - started) / alone.epochs)
        separate_cpu.append((time.process_time() - cpu_started) / alone.epochs)
        print(
            f"BENCH {name}_separate_{classifier}_fold1_seconds_per_epoch {separate_wall[-1]:.2f} s "
            f"(cpu {separate_cpu[-1]:.2f} s)  # {len(s.y_train)} training windows"
        )
    # Each classifier has 5 of the 20 fits, so the plain mean over classifiers is the per-fit mean.
    mean_wall, mean_cpu = sum(separate_wall) / len(separate_wall), sum(separate_cpu) / len(separate_cpu)
    print(f"BENCH {name}_separate_seconds_per_epoch_per_fit {mean_wall:.2f} s (cpu {mean_cpu:.2f} s)")
    print(
        f"BENCH {name}_stacked_speedup {mean_wall * model_epochs / wall:.1f} x (cpu {mean_cpu * model_epochs / cpu:.1f} x)"
    )


if __name__ == "__main__":
    main()

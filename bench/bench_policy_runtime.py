"""Policy step latency: one robot on one thread, and 16 robots batched.

    .venv/bin/python bench/bench_policy_runtime.py [--bundle DIR ...| --features RULE] [--steps N]

An ensemble bundle (`train` with the `fast` preset's default recipe) is timed with `--bundle DIR`: its
step also runs the logistic member and walks the gradient-boosted trees (policy.ensemble); a bundle
with a context rule (`train --context RULE`) also builds the context vector of the runner's last
frames (policy.temporal). `--bundle` may be repeated: the bundles are timed one after another in the
same run, each line prefixed by the bundle's place (`b1_`, `b2_`, ...) when there are several.
`--context-proxy RULE` also times each ensemble bundle without a context rule widened to read RULE's
context: the same CNNs and trees, the logistic members given zero weights for the context values
(`b1ctx_`, ...; repeated, one bundle per rule: `b1ctx1_`, `b1ctx2_`, ...). Its step does all the
context work (the frame history, the context vector, the wider member inputs) with trees of the
bundle's size, so it times a context bundle of that size without training one.

A step is `PolicyRunner.push` (frame checks, window update, the classifiers of
the decision point, threshold rule and vote). START_EPISODE evaluates two
classifiers (timing + OTP), the worst case. Also prints the torch forward of
one classifier for comparison with the numpy runtime. Prints `BENCH` lines, and first the folder of
the `policy` package timed (run from another folder with `PYTHONPATH=CHECKOUT` to time another
checkout's code, e.g. a `git worktree` of an earlier commit) and the load average.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import torch

import policy
from policy.bundle import PolicyBundle, default_bundle_path, load_bundle, save_bundle
from policy.features import FEATURE_RULES, PUBLISHED_RECIPE, FeatureRecipe
from policy.labels import CLASSIFIERS, classes_of
from policy.model import HandoverCNN
from policy.runner import BatchedPolicy, PolicyRunner
from policy.temporal import CONTEXT_RULES, context_rule


def _bundle(path: Path | None, rule: str | None = None) -> PolicyBundle:
    """The bundle at `path`, else the default one; with `rule`, an untrained bundle with that feature rule."""
    if path is not None:
        return load_bundle(path)
    if rule is None and (default_bundle_path() / "manifest.json").is_file():
        return load_bundle(default_bundle_path())
    # Latency does not depend on the weights: an untrained bundle is as good for timing.
    classifiers = {
        n: (HandoverCNN(len(classes_of(n))).weights(), np.zeros(100), np.ones(100)) for n in CLASSIFIERS
    }
    folder = Path(tempfile.mkdtemp()) / "bundle"
    recipe = FeatureRecipe(rule) if rule else PUBLISHED_RECIPE
    return save_bundle(
        folder, classifiers, preset={"name": "untrained"}, seed=0, training_data={}, recipe=recipe
    )


def context_proxy(bundle: PolicyBundle, rule: str) -> PolicyBundle:
    """`bundle` (an ensemble) with its logistic members widened by zero weights to read `rule`'s context."""
    width = context_rule(rule).width
    members = {}
    for name in bundle.classifiers:
        m = dict(bundle.members[name])
        m["logistic.mean"] = np.concatenate([m["logistic.mean"], np.zeros(width)])
        m["logistic.std"] = np.concatenate([m["logistic.std"], np.ones(width)])
        m["logistic.weight"] = np.concatenate(
            [m["logistic.weight"], np.zeros((width, m["logistic.weight"].shape[1]))]
        )
        members[name] = m
    entries = bundle.manifest.classifiers
    classifiers = {
        n: (bundle.weights[n], entries[n].input_mean, entries[n].input_std) for n in bundle.classifiers
    }
    return save_bundle(
        Path(tempfile.mkdtemp()) / "proxy",
        classifiers,
        preset={"name": "context proxy"},
        seed=0,
        training_data={"proxy_of": bundle.version},
        recipe=replace(bundle.recipe, context=rule),
        members=members,
    )


def _frames(rng: np.random.Generator, n: int) -> np.ndarray:
    frames = rng.uniform(-1, 1, (n, 25, 4))
    frames[:, :, 3] = rng.uniform(0, 1, (n, 25))
    return frames


class Timer:
    """Wall time and this thread's CPU time per call. On a shared, overloaded CPU the wall-time
    p99 measures the scheduler (a preempted step waits a whole time slice); the CPU-time p99
    measures the code."""

    def __init__(self) -> None:
        self.wall: list[float] = []
        self.cpu: list[float] = []

    def __enter__(self) -> Timer:
        self._w, self._c = time.perf_counter(), time.thread_time()
        return self

    def __exit__(self, *exc) -> None:
        self.wall.append(time.perf_counter() - self._w)
        self.cpu.append(time.thread_time() - self._c)

    def report(self, name: str, warmup: int = 5) -> None:
        for kind, samples in (("wall", self.wall), ("cpu", self.cpu)):
            p50, p99 = np.percentile(np.array(samples[warmup:]) * 1e3, [50, 99])
            print(f"BENCH {name}_{kind}_p50 {p50:.3f} ms")
            print(f"BENCH {name}_{kind}_p99 {p99:.3f} ms")


def bench_single(bundle: PolicyBundle, steps: int, point: str) -> Timer:
    runner = PolicyRunner(bundle, "bench")
    frames = _frames(np.random.default_rng(0), steps + 5)
    timer = Timer()
    for i, frame in enumerate(frames):
        with timer:
            runner.push(frame, 0.1 * i, point)
    return timer


def bench_batched(bundle: PolicyBundle, steps: int, robots: int) -> Timer:
    policy = BatchedPolicy(bundle)
    ids = [f"fetch{i}" for i in range(robots)]
    frames = _frames(np.random.default_rng(1), (steps + 5) * robots).reshape(steps + 5, robots, 25, 4)
    timer = Timer()
    for i in range(steps + 5):
        batch = {r: (frames[i, j], 0.1 * i, "START_EPISODE") for j, r in enumerate(ids)}
        with timer:
            policy.step(batch)
    return timer


def bench_torch_forward(bundle: PolicyBundle, steps: int) -> Timer:
    model = bundle.torch_model("episode_start")
    x = torch.from_numpy(_frames(np.random.default_rng(2), 5).reshape(1, 5, 100).astype(np.float32))
    timer = Timer()
    with torch.inference_mode():
        for _ in range(steps):
            with timer:
                torch.softmax(model(x), -1)
    return timer


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bundle", type=Path, action="append")
    parser.add_argument(
        "--features", choices=FEATURE_RULES, help="an untrained bundle with this feature rule"
    )
    parser.add_argument("--steps", type=int, default=5000)
    parser.add_argument(
        "--context-proxy",
        choices=tuple(CONTEXT_RULES),
        action="append",
        default=[],
        help="also time it widened to a context (repeatable)",
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    print(f"# code: {Path(policy.__file__).parent.parent}, load average {os.getloadavg()[0]:.1f}")
    paths = args.bundle or [None]
    runs = []
    for i, path in enumerate(paths):
        bundle = _bundle(path, args.features)
        runs.append((f"b{i + 1}_" if len(paths) > 1 or args.context_proxy else "", bundle))
        widen = (
            bundle.model_kind == "ensemble" and not bundle.context_rule
        )  # a context bundle is timed as it is
        for j, rule in enumerate(args.context_proxy if widen else ()):
            runs.append(
                (f"b{i + 1}ctx{j + 1 if len(args.context_proxy) > 1 else ''}_", context_proxy(bundle, rule))
            )
    for tag, bundle in runs:
        print(
            f"# {tag}bundle {bundle.version} (model kind {bundle.model_kind}, feature rule "
            f"{bundle.feature_rule}, context {bundle.context_rule}), {args.steps} steps, 1 torch thread"
        )
        for point, label in (
            ("START_EPISODE", "start_episode_2clf"),
            ("TRANSFER_COMPLETE", "transfer_complete_1clf"),
        ):
            bench_single(bundle, args.steps, point).report(f"{tag}policy_step_1robot_{label}")
        bench_batched(bundle, args.steps // 5, 16).report(f"{tag}policy_step_16robots_batched")
        bench_torch_forward(bundle, args.steps // 5).report(f"{tag}torch_forward_1clf_inference_mode")
    print(f"# load average at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()

"""The runner's fast paths against the reference functions they equal, on the same inputs, in one run.

    .venv/bin/python bench/bench_serving_paths.py [--bundle DIR] [--repeats N]

Per step of one robot (cpu time of the thread, p50 / p99 over N calls, the two interleaved in rounds
of 100 so both see the same load): the context vector of a runner's history by
`policy.context_builder.ContextBuilder` against `policy.temporal.context_vector`, per rule; the
body-v1 window by `policy.body_window.BodyWindow` against `policy.features.apply_rule`; the two CNNs
of START_EPISODE by `policy.joint_models.JointCNN` against one after the other; one input's boosted
trees by `NumpyForest`'s one-input walk against its level walk (the bundle's `episode_start` and
`otp` forests). Inputs: random pose frames, as bench_policy_runtime. Prints `BENCH` lines.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from policy.body_window import BodyWindow
from policy.bundle import default_bundle_path, load_bundle
from policy.context_builder import ContextBuilder
from policy.ensemble import boosting_features, cnn_of
from policy.features import BODY_V1, apply_rule
from policy.joint_models import JointCNN
from policy.temporal import CONTEXT_RULES, context_vector

PAIRS = ("episode_start", "otp")


def _inputs(rng: np.random.Generator, n: int, steps: int) -> list[np.ndarray]:
    k = rng.uniform(-1, 1, (n, steps, 25, 4))
    k[..., 3] = rng.uniform(0, 1, (n, steps, 25))
    return list(k.reshape(n, steps, 100).astype(np.float32))


def compare(name: str, fast, reference, inputs: list, repeats: int) -> None:
    """Both functions over the inputs in interleaved rounds; BENCH lines for each."""
    times: dict[str, list[float]] = {"fast": [], "reference": []}
    for start in range(0, repeats, 100):
        for kind, fn in (("fast", fast), ("reference", reference)):
            for i in range(start, min(start + 100, repeats)):
                x = inputs[i % len(inputs)]
                t = time.thread_time()
                fn(x)
                times[kind].append(time.thread_time() - t)
    for kind, samples in times.items():
        p50, p99 = np.percentile(np.array(samples) * 1e3, [50, 99])
        print(f"BENCH {name}_{kind}_cpu_p50 {p50:.4f} ms")
        print(f"BENCH {name}_{kind}_cpu_p99 {p99:.4f} ms")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bundle", type=Path, default=default_bundle_path())
    parser.add_argument("--repeats", type=int, default=3000)
    args = parser.parse_args()
    print(f"# load average {os.getloadavg()[0]:.1f}")
    rng = np.random.default_rng(0)
    for rule, spec in CONTEXT_RULES.items():
        builder = ContextBuilder(rule)
        compare(
            f"context_{rule}",
            builder.vector,
            lambda h, rule=rule: context_vector(h, BODY_V1, rule),
            _inputs(rng, 200, spec.steps),
            args.repeats,
        )
    compare(
        "window_body_v1",
        BodyWindow(5).window,
        lambda w: apply_rule(w, BODY_V1),
        _inputs(rng, 200, 5),
        args.repeats,
    )
    bundle = load_bundle(args.bundle)
    models = [bundle.numpy_models[n] for n in PAIRS]
    cnns = [cnn_of(m) for m in models]
    joint = JointCNN(cnns)
    windows = [w[None] for w in _inputs(rng, 200, 5)]
    compare(
        "cnn_start_episode_2clf",
        joint.probabilities,
        lambda x: [c.probabilities(x) for c in cnns],
        windows,
        args.repeats,
    )
    for name, model in zip(PAIRS, models):
        if hasattr(model, "forest"):
            forest = model.forest
            context = rng.normal(size=(len(windows), bundle.context_width))  # what a context bundle adds
            rows = [
                np.concatenate([boosting_features(w.astype(np.float64))[0], c])
                for w, c in zip(windows, context)
            ]
            compare(
                f"trees_{name}",
                forest._leaf_of_one,
                lambda x, f=forest: f._leaves(x[None]),
                rows,
                args.repeats,
            )
    print(f"# load average at the end {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()

"""A console retraining job: its duration, and what it costs the live loop that shares the process.

    .venv/bin/python bench/bench_retrain_job.py [--participants 2] [--minutes 20] [--threads 1]

Synthesises FACT sessions, imports them into a fresh study record, then runs
the job's worker (`server.retrain_jobs.train_job`, fast preset) in a thread,
as `POST /api/models/retrain` does, while the main thread keeps stepping a
`PolicyRunner` (the live loop's work per pose frame). Prints `BENCH` lines:
job time, and policy-step latency p50/p99 with and without the job running.
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from policy.bundle import default_bundle_path, load_bundle
from policy.runner import PolicyRunner
from robot_bridge.sim.synth import synthesize
from server.api_models import RetrainIn
from server.fact_io import import_fact_file
from server.retrain_jobs import RetrainJob, train_job
from server.store import open_store


def _steps(runner: PolicyRunner, stop: threading.Event | None, count: int) -> list[float]:
    """Policy steps every 2 ms (5x a 100 Hz pose stream), wall time of each, until `stop` or `count`."""
    rng = np.random.default_rng(0)
    frames = rng.uniform(-1, 1, (256, 25, 4))
    frames[:, :, 3] = 0.9
    runner.reset()
    out: list[float] = []
    t = 0.0
    while (stop is None and len(out) < count) or (stop is not None and not stop.is_set()):
        started = time.perf_counter()
        runner.push(frames[len(out) % len(frames)], t, "START_EPISODE")
        out.append(time.perf_counter() - started)
        t += 0.1
        time.sleep(0.002)
    return out


def _percentiles(values: list[float]) -> tuple[float, float]:
    ms = np.asarray(values) * 1000
    return float(np.percentile(ms, 50)), float(np.percentile(ms, 99))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=2)
    parser.add_argument("--minutes", type=float, default=20.0)
    parser.add_argument(
        "--threads", type=int, default=1, help="torch threads of the job (the server's default: 1)"
    )
    args = parser.parse_args()
    tmp = Path(tempfile.mkdtemp(prefix="bench-retrain-"))
    files = synthesize(args.participants, args.minutes, tmp / "synth", seed=3, progress=False)
    store = open_store(tmp / "study.db")
    for path in files:
        import_fact_file(store, path)
    store.close()
    runner = PolicyRunner(load_bundle(default_bundle_path()), "bench")
    idle = _steps(runner, None, 2000)

    job = RetrainJob(
        "bench", RetrainIn(), default_bundle_path().name, default_bundle_path(), tmp / "models" / "new"
    )
    result: dict = {}
    stop = threading.Event()

    def work() -> None:
        started = time.perf_counter()
        result["bundle"] = train_job(job, tmp / "study.db", args.threads)
        result["seconds"] = time.perf_counter() - started
        stop.set()

    worker = threading.Thread(target=work)
    worker.start()
    busy = _steps(runner, stop, 0)
    worker.join()
    rows = args.participants * args.minutes * 600
    print(f"BENCH retrain_job_fast_{args.participants}x{args.minutes:g}min {result['seconds']:.1f} s")
    print(f"BENCH retrain_job_rows {rows:.0f} rows")
    for name, values in (("idle", idle), ("during_retrain", busy)):
        p50, p99 = _percentiles(values)
        print(f"BENCH policy_step_{name}_p50 {p50:.3f} ms")
        print(f"BENCH policy_step_{name}_p99 {p99:.3f} ms")


if __name__ == "__main__":
    main()

"""Synthesis speed: 20 simulated participants x 60 minutes (target < 2 min on 2 cores), plus the
closed-loop cost of one simulator step. Prints `BENCH <name> <value> <unit>` lines.

    .venv/bin/python bench/bench_synth.py [--participants 20] [--minutes 60] [--workers 2]
"""

from __future__ import annotations

import argparse
import os
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from robot_bridge.sim.participant import ParticipantProfile  # noqa: E402
from robot_bridge.sim.synth import synthesize  # noqa: E402
from robot_bridge.sim.teleoperator import ScriptedTeleoperator  # noqa: E402
from robot_bridge.sim.world import SimWorld  # noqa: E402


def _cpu_seconds() -> float:
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def bench_synthesis(participants: int, minutes: float, workers: int) -> None:
    with tempfile.TemporaryDirectory() as out:
        cpu0, t0 = _cpu_seconds(), time.perf_counter()
        paths = synthesize(participants=participants, minutes=minutes, out_dir=out, seed=0, workers=workers)
        wall, cpu = time.perf_counter() - t0, _cpu_seconds() - cpu0
        size = sum(p.stat().st_size for p in paths) / 1e6
    name = f"synth_{participants}x{minutes:g}"
    print(f"BENCH {name}_seconds {wall:.1f} s")
    print(f"BENCH {name}_cpu_seconds {cpu:.1f} s")
    print(f"BENCH {name}_megabytes {size:.0f} MB")
    print(f"BENCH synth_load_average_1min {os.getloadavg()[0]:.1f} processes")


def bench_live_step(steps: int = 6000) -> None:
    """What a bridge pays per 0.1 s of simulated time: teleoperator, world step, snapshot and pose."""
    world = SimWorld(ParticipantProfile.sample(np.random.default_rng(0), 0), 0)
    teleop = ScriptedTeleoperator(world, 0)
    samples = np.empty(steps)
    for i in range(steps):
        t0 = time.perf_counter()
        teleop.step()
        world.robot()
        world.pose()
        world.step(0.1)
        samples[i] = time.perf_counter() - t0
    print(f"BENCH sim_live_step_p50 {np.percentile(samples, 50) * 1e6:.0f} us")
    print(f"BENCH sim_live_step_p99 {np.percentile(samples, 99) * 1e6:.0f} us")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=20)
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    bench_live_step()
    bench_synthesis(args.participants, args.minutes, args.workers)


if __name__ == "__main__":
    main()

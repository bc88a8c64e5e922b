"""FACT import/export of a one-hour session (36,000 rows x 148 columns).

Figures: reading and writing the CSV, `import` (CSV -> SQLite, one transaction)
and `export` (SQLite -> CSV), each over `--repeats` runs: wall seconds (median
and best) and this process's CPU seconds (median; all threads, and the calling
thread alone, which is the part that cannot overlap), so a figure taken on a
shared machine can be told apart from the code's own cost (CPU well under
wall: the process waited for a core). Comparison measured in the
same run: Python's csv module reading/writing the same file cell by cell.

    .venv/bin/python bench/bench_fact_io.py [--rows 36000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import csv
import os
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from policy.fact_csv import read_fact_csv, write_fact_csv  # noqa: E402
from policy.fact_session import FactSession  # noqa: E402
from server.fact_io import export_fact_file, import_fact_file  # noqa: E402
from server.store import open_store  # noqa: E402


def one_hour_session(rows: int) -> FactSession:
    rng = np.random.default_rng(0)
    session = FactSession.empty("p1_2022-07-25", rows)
    session.time = np.array([0.1 * i for i in range(rows)])
    session.episode = np.arange(rows) // 1200
    session.categories[:] = rng.integers(0, 3, session.categories.shape)
    session.numeric[:] = rng.uniform(
        -1, 1, session.numeric.shape
    )  # full 17-digit floats, like the real files
    session.pose[:50] = 0.0
    return session


def timed_runs(fn, runs: int) -> tuple[list[float], list[float], list[float]]:
    """Wall, process CPU (all threads) and calling-thread CPU seconds of each run of `fn`."""
    walls, cpus, thread_cpus = [], [], []
    for _ in range(runs):
        cpu0, thread0, start = time.process_time(), time.thread_time(), time.perf_counter()
        fn()
        walls.append(time.perf_counter() - start)
        cpus.append(time.process_time() - cpu0)
        thread_cpus.append(time.thread_time() - thread0)
    return walls, cpus, thread_cpus


def report(name: str, fn, runs: int) -> None:
    """Median and best wall; median CPU of all threads and of the calling thread (the serial part)."""
    walls, cpus, thread_cpus = timed_runs(fn, runs)
    print(f"BENCH {name} {statistics.median(walls):.3f} s")
    print(f"BENCH {name}_best {min(walls):.3f} s")
    print(f"BENCH {name}_cpu {statistics.median(cpus):.3f} s")
    print(f"BENCH {name}_main_thread_cpu {statistics.median(thread_cpus):.3f} s")


def median_seconds(fn, runs: int) -> float:
    return statistics.median(timed_runs(fn, runs)[0])


def python_csv_read(path: Path) -> None:
    with open(path, newline="") as f:
        reader = csv.reader(f, quotechar="|")
        next(reader)
        for row in reader:
            [float(v) for v in row[8:]]


def python_csv_write(session: FactSession, path: Path) -> None:
    with open(path, "w", newline="") as f:
        writer = csv.writer(f, quotechar="|")
        for i, row in enumerate(session.numeric.tolist()):
            writer.writerow(
                [
                    int(session.episode[i]),
                    session.time[i],
                    "TO PARTICIPANT",
                    "N/A",
                    "N/A",
                    "STATIONARY",
                    "STATIONARY",
                    "MIDDLE",
                    *row,
                ]
            )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rows", type=int, default=36000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    runs = args.repeats
    session = one_hour_session(args.rows)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        csv_path = tmp / "p1_2022-07-25.csv"
        write_fact_csv(session, csv_path)
        size_mb = csv_path.stat().st_size / 1e6
        print(
            f"# {args.rows} rows, {size_mb:.1f} MB CSV, {runs} runs each, load average {os.getloadavg()[0]:.2f}"
        )
        report("fact_csv_read", lambda: read_fact_csv(csv_path), runs)
        report("fact_csv_write", lambda: write_fact_csv(session, tmp / "w.csv"), runs)
        counter = iter(range(100))

        def do_import() -> None:
            store = open_store(tmp / f"import{next(counter)}.db")
            import_fact_file(store, csv_path)
            store.close()

        report("fact_import_36k", do_import, runs)
        store = open_store(tmp / "export.db")
        sid = import_fact_file(store, csv_path)
        report("fact_export_36k", lambda: export_fact_file(store, sid, tmp / "out.csv"), runs)
        assert (tmp / "out.csv").read_bytes() == csv_path.read_bytes(), "export is not byte-identical"
        store.close()
        db_mb = (tmp / "export.db").stat().st_size / 1e6
        print(f"BENCH fact_db_size_36k {db_mb:.1f} MB")
        print(f"BENCH python_csv_read_baseline {median_seconds(lambda: python_csv_read(csv_path), 1):.3f} s")
        print(
            f"BENCH python_csv_write_baseline {median_seconds(lambda: python_csv_write(session, tmp / 'py.csv'), 1):.3f} s"
        )
        print(f"# load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()

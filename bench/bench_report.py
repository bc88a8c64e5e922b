"""Study report speed: N simulated one-hour sessions (synth + import), half of them relabelled `assist`
so the comparison has two conditions, then the report's steps timed. Prints `BENCH <name> <value> <unit>`.

    .venv/bin/python bench/bench_report.py [--participants 4] [--minutes 60]
"""

from __future__ import annotations

import argparse
import resource
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from robot_bridge.sim.synth import synthesize  # noqa: E402
from server.fact_io import import_fact_file  # noqa: E402
from server.report.output import report_tables, write_report  # noqa: E402
from server.report.plots import PLOTS, plot_png  # noqa: E402
from server.report.record import load_record  # noqa: E402
from server.store import open_store  # noqa: E402


def _cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _timed(name: str, fn):
    cpu0, t0 = _cpu(), time.perf_counter()
    result = fn()
    print(f"BENCH report_{name}_seconds {time.perf_counter() - t0:.3f} s (cpu {_cpu() - cpu0:.3f} s)")
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--participants", type=int, default=4)
    parser.add_argument("--minutes", type=float, default=60.0)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        paths = synthesize(
            participants=args.participants, minutes=args.minutes, out_dir=tmp, seed=0, workers=2
        )
        store = open_store(Path(tmp) / "study.db")
        for path in paths:
            import_fact_file(store, path)
        store.conn.execute("UPDATE sessions SET condition = 'assist' WHERE id % 2 = 0")
        episodes = store.db.execute("SELECT count(*) FROM episodes").fetchone()[0]
        print(f"BENCH report_sessions {len(paths)} sessions ({episodes} episodes, {args.minutes:g} min each)")
        _timed(
            "imports_scipy_matplotlib", lambda: (__import__("scipy.stats"), __import__("matplotlib.figure"))
        )
        record = _timed("load_record", lambda: load_record(store))
        _timed("tables_and_statistics", lambda: report_tables(record))
        _timed("plots", lambda: [plot_png(name, record) for name in PLOTS])
        _timed("write_report", lambda: write_report(record, Path(tmp) / "report"))
        store.close()


if __name__ == "__main__":
    main()

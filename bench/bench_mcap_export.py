"""`export-mcap` of a one-hour session: 36,000 frames (base and gripper PoseStamped, state, 25-keypoint
pose) plus one prediction per step and 100 proposals and decisions, from a real SQLite file; then the
same with the 108,000 pose frames (30 Hz) a live session also keeps.

Figures over `--repeats` runs: wall seconds (median, best), this process's CPU seconds (median), the MCAP
file size, and, measured in the same run for comparison, the FACT CSV export of the same session.

    .venv/bin/python bench/bench_mcap_export.py [--rows 36000] [--repeats 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from bench_fact_io import one_hour_session, report  # noqa: E402

from policy.fact_csv import write_fact_csv  # noqa: E402
from server.fact_io import export_fact_file, import_fact_file  # noqa: E402
from server.mcap_export import write_mcap  # noqa: E402
from server.store import open_store  # noqa: E402


def add_policy_record(store, session_id: int, rows: int) -> None:
    with store.conn:
        store.conn.executemany(
            "INSERT INTO predictions (session_id, time_s, created_at, model_version, decision_point, classifier, "
            "probabilities, thresholds, vote_window_s, decision) VALUES (?, ?, 0, 'hc-1', 'START_EPISODE', "
            "'episode_start', '[0.8, 0.2]', '[0.5]', 0.5, NULL)",
            [(session_id, 0.1 * i) for i in range(rows)],
        )
        for k in range(100):
            store.conn.execute(
                "INSERT INTO proposals (id, session_id, created_at, time_s, decision_point, primitive, otp, "
                "confidence, probabilities, mode, status) VALUES (?, ?, 0, ?, 'START_EPISODE', 'APPROACH', "
                "'LEFT', 0.8, '{\"otp\": [0.7, 0.2, 0.1]}', 'assist', 'approved')",
                [f"p{k}", session_id, 36.0 * k],
            )
            store.conn.execute(
                "INSERT INTO decisions (session_id, proposal_id, created_at, time_s, actor, action, details) "
                "VALUES (?, ?, 0, ?, 'tab1', 'approve', '{}')",
                [session_id, f"p{k}", 36.0 * k + 1],
            )


def add_live_pose_frames(store, session_id: int, count: int) -> None:
    started = store.session(session_id)["started_at"]
    rng = np.random.default_rng(1)
    with store.conn:
        store.conn.executemany(
            "INSERT INTO pose_frames (session_id, seq, robot_time, received_at, pose) VALUES (?, ?, ?, ?, ?)",
            [
                (session_id, k, k / 30, started + k / 30, rng.uniform(-1, 1, 100).tobytes())
                for k in range(count)
            ],
        )


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--rows", type=int, default=36000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        csv_path = tmp / "p1_2022-07-25.csv"
        write_fact_csv(one_hour_session(args.rows), csv_path)
        store = open_store(tmp / "study.db")
        sid = import_fact_file(store, csv_path)
        add_policy_record(store, sid, args.rows)
        print(f"# {args.rows} frames, {args.repeats} runs each, load average {os.getloadavg()[0]:.2f}")
        report("mcap_export_1h", lambda: write_mcap(store, sid, tmp / "out.mcap"), args.repeats)
        print(f"BENCH mcap_file_size_1h {(tmp / 'out.mcap').stat().st_size / 1e6:.1f} MB")
        report(
            "fact_export_1h_same_session", lambda: export_fact_file(store, sid, tmp / "out.csv"), args.repeats
        )
        add_live_pose_frames(store, sid, args.rows * 3)  # what a live session also keeps: 30 Hz pose frames
        live = tmp / "live.mcap"
        report("mcap_export_1h_with_30hz_pose_frames", lambda: write_mcap(store, sid, live), args.repeats)
        print(f"BENCH mcap_file_size_1h_with_30hz_pose_frames {live.stat().st_size / 1e6:.1f} MB")
        store.close()
        print(f"# load average at the end {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()

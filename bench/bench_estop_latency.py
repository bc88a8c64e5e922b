"""E-stop -> robot acknowledgement, with the study record idle, write-locked, or taking an import.

A real server (`handover-console serve`) and a simulated Fetch (`bridge --backend
sim`) as subprocesses. Each trial starts a manual APPROACH, posts the e-stop and
waits for the ESTOP command's acknowledgement to come back on the operator's
WebSocket (the robot acked it: it has been told), then resets; while the database is
busy, e-stops follow each other 0.1 s apart (the robot obeys ESTOP even when latched)
and one reset ends the condition. Three conditions:

- idle: nothing else touches the database;
- lock: a second sqlite3 connection holds `BEGIN IMMEDIATE` for `--lock-s` seconds
  (the issue's 30 s) while trials run back to back;
- import: `handover-console import` of `--files` one-hour FACT files into the live database.

Afterwards every e-stop's command row must be in the record. Figures: p50 / p99 /
max of POST -> ack (ms), how many e-stops were recorded, and where the time went
(p99 of: POST -> command stamped by the server, -> the robot had it, -> ack back).

    .venv/bin/python bench/bench_estop_latency.py [--trials 20] [--lock-s 30]
"""

from __future__ import annotations

import argparse
import sqlite3
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.integration.bridge_rig import wait_until  # noqa: E402
from tests.integration.server_rig import ServerProcess, SimBridge, WsClient  # noqa: E402

ROBOT = "bench1"
POSTED: dict[str, float] = {}  # e-stop command id -> when its POST was sent (for the split below)


def acked(command_id: str):
    return lambda m: (
        m["type"] == "command" and m["command"]["command_id"] == command_id and m["command"]["acked"]
    )


def one_trial(server: ServerProcess, ws: WsClient, timeout: float) -> tuple[float, str]:
    """E-stop, wait for the robot's ack on the WebSocket, reset; (POST -> ack in s, e-stop command id)."""
    latency, command_id = estop_only(server, ws, timeout)
    deadline = time.time() + timeout
    while server.robot(ROBOT)["estop"]["latched"]:  # a RESET that waited too long is refused (expired): again
        if time.time() > deadline:
            raise RuntimeError("the e-stop could not be reset")
        server.post(f"/api/robots/{ROBOT}/estop/reset")
        try:
            wait_until(lambda: not server.robot(ROBOT)["estop"]["latched"], 2, "the reset", poll=0.01)
        except AssertionError:
            pass
    return latency, command_id


def approach(server: ServerProcess) -> None:
    """A manual APPROACH under way (the issue's scenario); the first e-stop after it stops it."""
    server.post(f"/api/robots/{ROBOT}/primitive", {"primitive": "APPROACH", "otp": "MIDDLE"})
    wait_until(
        lambda: (server.robot(ROBOT)["state"] or {}).get("primitive"), 5, "APPROACH under way", poll=0.02
    )


def split(name: str, ids: list[str], db: Path) -> None:
    """Where the time went (p99, ms): POST -> command stamped by the server, stamped -> the robot had it
    (its ack's `robot_time`), robot -> the server had the ack. One clock: everything runs on this machine."""
    with sqlite3.connect(db) as conn:
        rows = conn.execute(
            "SELECT c.id, c.issued_at, a.robot_time, a.received_at FROM commands c JOIN acks a ON a.command_id = c.id"
            f" WHERE c.id IN ({','.join('?' * len(ids))})",
            ids,
        ).fetchall()
    parts = np.array(
        [(issued - POSTED[cid], robot - issued, back - robot) for cid, issued, robot, back in rows]
    )
    if len(parts):
        p99 = np.percentile(parts * 1000, 99, axis=0)
        print(
            f"BENCH estop_split_{name}_p99 server {p99[0]:.1f} / to robot {p99[1]:.1f} / ack back {p99[2]:.1f} ms"
        )


def figures(name: str, times: list[float]) -> None:
    ms = np.array(times) * 1000
    print(f"BENCH estop_ack_{name}_trials {len(ms)}")
    print(f"BENCH estop_ack_{name}_p50 {np.percentile(ms, 50):.1f} ms")
    print(f"BENCH estop_ack_{name}_p99 {np.percentile(ms, 99):.1f} ms")
    print(f"BENCH estop_ack_{name}_max {ms.max():.1f} ms", flush=True)


def hold_lock(db: Path, seconds: float, held: threading.Event) -> None:
    conn = sqlite3.connect(db, timeout=60, isolation_level=None)
    conn.execute("BEGIN IMMEDIATE")
    conn.execute("UPDATE sessions SET notes = notes WHERE id = (SELECT max(id) FROM sessions)")
    held.set()
    time.sleep(seconds)
    conn.execute("COMMIT")
    conn.close()


def estop_only(server: ServerProcess, ws: WsClient, timeout: float) -> tuple[float, str]:
    """One more e-stop (the robot obeys ESTOP even when latched) and its ack; no reset."""
    started = time.time()
    answer = server.post(f"/api/robots/{ROBOT}/estop").json()
    command_id = answer.get("command_id")
    if command_id is None:
        raise RuntimeError(f"e-stop answered {answer}")
    POSTED[command_id] = started
    return ws.wait(acked(command_id), timeout, "the e-stop's ack")["_received"] - started, command_id


def run_while(server, ws, busy: threading.Thread | subprocess.Popen, timeout: float):
    """E-stops back to back (0.1 s apart) while `busy` runs, then one reset."""
    times, ids, starts = [], [], []
    began = time.time()
    while busy.is_alive() if isinstance(busy, threading.Thread) else busy.poll() is None:
        starts.append(time.time() - began)
        latency, command_id = estop_only(server, ws, timeout)
        times.append(latency)
        ids.append(command_id)
        time.sleep(0.1)
    if times:  # when the worst one came: in the middle, or as the database was let go
        print(
            f"BENCH estop_ack_worst_started_at {starts[times.index(max(times))]:.1f} s into {time.time() - began:.1f} s"
        )
    if ids:
        one_trial(server, ws, timeout)  # leaves the robot reset
    return times, ids


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=20)
    parser.add_argument("--lock-s", type=float, default=30.0)
    parser.add_argument("--rows", type=int, default=36000, help="rows of the imported FACT file")
    parser.add_argument(
        "--files", type=int, default=4, help="one-hour FACT files imported (one transaction each)"
    )
    parser.add_argument("--only", choices=("idle", "lock", "import"), action="append")
    args = parser.parse_args()
    only = set(args.only or ("idle", "lock", "import"))
    timeout = args.lock_s + 30
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        server = ServerProcess(tmp, log_level="ERROR")
        server.http.timeout = httpx.Timeout(timeout)  # before the fix an e-stop waited for the lock
        bridge = SimBridge(ROBOT, server.zenoh_endpoint, 3.0)
        ws = None
        all_ids: list[str] = []
        groups: list[tuple[str, list[str]]] = []
        try:
            server.wait_robot(ROBOT)
            server.post("/api/sessions", {"participant_code": "B1", "condition": "teleop", "robot_id": ROBOT})
            server.post(f"/api/robots/{ROBOT}/lease", {"take_over": False})
            wait_until(lambda: server.robot(ROBOT)["state"], 10, "robot state")
            ws = WsClient(server)
            if "idle" in only:
                approach(server)
                times, ids = zip(*[one_trial(server, ws, timeout) for _ in range(args.trials)])
                all_ids += ids
                groups.append(("idle", list(ids)))
                figures("idle", list(times))
            if "lock" in only:
                approach(server)
                held = threading.Event()
                locker = threading.Thread(target=hold_lock, args=(server.db, args.lock_s, held), daemon=True)
                locker.start()
                held.wait(10)
                times, ids = run_while(server, ws, locker, timeout)
                locker.join()
                all_ids += ids
                groups.append((f"write_lock_{args.lock_s:.0f}s", ids))
                figures(f"write_lock_{args.lock_s:.0f}s", times)
            if "import" in only:
                from tests.integration.bridge_rig import write_fact_file

                facts = [
                    str(write_fact_file(tmp / f"p{7 + i}_2022-07-25.csv", rows=args.rows, episodes=30))
                    for i in range(args.files)
                ]
                importer = subprocess.Popen(
                    [sys.executable, "-m", "server.cli", "import", *facts, "--db", str(server.db)],
                    cwd=REPO,
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.PIPE,
                )
                time.sleep(0.3)  # the importer has started parsing and writing
                times, ids = run_while(server, ws, importer, timeout)
                importer.wait()
                all_ids += ids
                groups.append(("during_import", ids))
                if times:
                    figures("during_import", times)
                else:
                    print("BENCH estop_ack_during_import_trials 0 (the import finished first)")
            deadline = time.time() + 60
            while True:
                with sqlite3.connect(server.db) as conn:
                    found = {r[0] for r in conn.execute("SELECT id FROM commands WHERE name = 'ESTOP'")}
                    acks = {r[0] for r in conn.execute("SELECT command_id FROM acks")}
                if set(all_ids) <= found & acks or time.time() > deadline:
                    break
                time.sleep(0.2)
            print(f"BENCH estop_recorded {len(set(all_ids) & found)} of {len(all_ids)}")
            for name, ids in groups:
                split(name, ids, server.db)
        finally:
            if ws is not None:
                ws.close()
            bridge.stop()
            server.stop()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

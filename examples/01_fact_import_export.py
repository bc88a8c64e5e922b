"""Example 1: bring a FACT session into the study database and take it back out unchanged.

    .venv/bin/python examples/01_fact_import_export.py [FILE.csv]

Without a file it writes a small synthetic session first (no dataset needed).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from policy.episodes import summarise_episodes  # noqa: E402
from policy.fact_csv import read_fact_csv, write_fact_csv  # noqa: E402
from policy.fact_session import FactSession  # noqa: E402
from server.fact_io import export_fact_file, import_fact_file  # noqa: E402
from server.store import open_store  # noqa: E402


def small_session(path: Path) -> Path:
    session = FactSession.empty("p1_example", 600)
    session.time = np.array([0.1 * i for i in range(600)])
    session.episode = np.arange(600) // 200
    session.numeric[:] = np.random.default_rng(0).uniform(-1, 1, session.numeric.shape)
    write_fact_csv(session, path)
    return path


def main() -> None:
    with tempfile.TemporaryDirectory() as tmp:
        source = Path(sys.argv[1]) if len(sys.argv) > 1 else small_session(Path(tmp) / "p1_example.csv")
        session = read_fact_csv(source)
        print(f"{source.name}: {len(session)} rows, {len(summarise_episodes(session))} episodes")
        store = open_store(Path(tmp) / "study.db")
        session_id = import_fact_file(store, source)
        out = export_fact_file(store, session_id, Path(tmp) / "exported.csv")
        same = out.read_bytes() == source.read_bytes()
        print(f"imported as session {session_id}; exported file identical to the source: {same}")


if __name__ == "__main__":
    main()

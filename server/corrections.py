"""Exports of a session as training data: the FACT CSV of what the robot did, and the corrections file.

Corrections (docs/DATA.md): one row per operator or server decision, plus one per
proposal nobody decided on (superseded), with what the policy proposed (primitive,
OTP, probabilities) beside what was done, so a model can be retrained on the
operator's corrections.
"""

from __future__ import annotations

import csv
import io
import itertools
import json
import tempfile
from pathlib import Path

from policy.fact_csv import HeaderStyle, write_fact_chunks, write_fact_csv
from policy.fact_schema import HandoverType, Quality
from policy.fact_session import FactSession
from policy.vocabulary import DecisionAction
from server.fact_io import OutputPathError, check_output_path, iter_fact_chunks, output_files
from server.recorder import read_store
from server.store import Store

CORRECTION_COLUMNS = (
    "session_id",
    "time_s",
    "created_at",
    "decision_point",
    "proposal_id",
    "proposed_primitive",
    "proposed_otp",
    "confidence",
    "probabilities",
    "model_version",
    "mode",
    "action",
    "actor",
    "executed_primitive",
    "executed_otp",
    "reaction_time_s",
    "corrected",
    "prediction",
    "person",
    "episode",
)
DERIVED = 4  # the columns after `reaction_time_s`: computed below, not selected
AGREES = {
    DecisionAction.APPROVE,
    DecisionAction.AUTO_EXECUTE,
}  # the operator (or the grace period) accepted the proposal as it was


def correction_rows(store: Store, session_id: int) -> list[dict]:
    store.session(session_id)  # StoreError for an unknown session
    cur = store.db.execute(
        "SELECT d.session_id, d.time_s, d.created_at, p.decision_point, d.proposal_id, d.proposed_primitive, d.proposed_otp,"
        " p.confidence, p.probabilities, p.model_version, json_extract(d.details, '$.mode'), d.action, d.actor,"
        " d.executed_primitive, d.executed_otp, d.reaction_time_s, d.details, json_extract(d.details, '$.person')"
        " FROM decisions d LEFT JOIN proposals p ON p.id = d.proposal_id WHERE d.session_id = ?"
        " UNION ALL SELECT p.session_id, p.time_s, p.created_at, p.decision_point, p.id, p.primitive, p.otp, p.confidence,"
        " p.probabilities, p.model_version, p.mode, p.status, 'server', NULL, NULL, NULL, '{}', NULL"
        " FROM proposals p WHERE p.session_id = ? AND NOT EXISTS (SELECT 1 FROM decisions d WHERE d.proposal_id = p.id)"
        " ORDER BY 3",
        [session_id, session_id],
    )
    fetched = cur.fetchall()
    starts = store.db.execute(
        "SELECT start_time_s, number FROM episodes WHERE session_id = ? ORDER BY start_time_s", [session_id]
    ).fetchall()
    rows = []
    for values in fetched:
        row = dict(zip(CORRECTION_COLUMNS[:-DERIVED], values[:-2]))
        details = json.loads(values[-2] or "{}")
        row["decision_point"] = row["decision_point"] or details.get("decision_point")
        row["corrected"] = int(row["proposal_id"] is not None and row["action"] not in AGREES)
        row["prediction"] = json.dumps(details.get("prediction", {}), separators=(",", ":"))
        row["person"] = values[-1]
        row["episode"] = _episode_at(starts, row["time_s"])
        rows.append(row)
    return rows


def _episode_at(starts: list[tuple[float, int]], time_s: float | None) -> int:
    """FACT numbering: the last episode started by `time_s` (rows before the first start are episode 0)."""
    number = 0
    for start, n in starts:
        if time_s is None or start > time_s + 1e-9:
            break
        number = n
    return number


def write_corrections(store: Store, session_id: int, out: str | Path) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="") as f:
        _write(f, correction_rows(store, session_id))
    return out


def _write(f, rows: list[dict]) -> None:
    writer = csv.DictWriter(f, fieldnames=CORRECTION_COLUMNS, lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)


def with_annotations(store: Store, session_id: int, session: FactSession) -> FactSession:
    """Live sessions: write the observer's latest labels into FACT's per-episode quality and type columns."""
    if store.session(session_id)["source"] != "live":
        return session
    latest = store.db.execute(
        "SELECT episode, quality, handover_type FROM annotations a WHERE session_id = ? AND revision ="
        " (SELECT max(revision) FROM annotations b WHERE b.session_id = a.session_id AND b.episode = a.episode)",
        [session_id],
    ).fetchall()
    for episode, quality, handover_type in latest:
        rows = session.episode == episode
        if quality in (Quality.GOOD.value, Quality.BAD.value):  # FACT writes NEUTRAL as N/A
            session.codes("handover quality")[rows] = Quality(quality).code
        if handover_type:
            session.codes("handover type")[rows] = HandoverType(handover_type).code
    return session


def export_session(
    store: Store,
    session_id: int,
    out: str | Path,
    header: HeaderStyle | str = HeaderStyle.QUIRKY,
    corrections: str | Path | None = None,
) -> tuple[Path, Path]:
    """FACT CSV (labels included) and the corrections file (default: `<out stem>.corrections.csv`).

    Both paths are checked before anything is written, and both files appear only if both were
    written (OutputPathError, StoreError or OSError otherwise, with no file left behind).
    """
    out = check_output_path(out)
    target = check_output_path(corrections if corrections else out.with_name(out.stem + ".corrections.csv"))
    if out.resolve() == target.resolve():
        raise OutputPathError(f"{out}: the FACT file and the corrections file must be different files")
    live = store.session(session_id)["source"] == "live"
    chunks = iter_fact_chunks(store, session_id)
    first = next(chunks)  # StoreError for a session without frames, before any file is created
    with output_files(out, target) as (fact_temp, corrections_temp):
        if live:
            session = with_annotations(store, session_id, FactSession.concat([first, *chunks]))
            write_fact_csv(session, fact_temp, header=header)
        else:
            write_fact_chunks(itertools.chain([first], chunks), fact_temp, header=header)
        write_corrections(store, session_id, corrections_temp)
    return out, target


def fact_csv_text(db_path: str | Path, session_id: int) -> str:
    store = read_store(db_path)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            path, _ = export_session(store, session_id, Path(tmp) / "session.csv")
            with path.open(newline="") as f:  # keep FACT's \r\n line endings
                return f.read()
    finally:
        store.close()


def corrections_csv_text(db_path: str | Path, session_id: int) -> str:
    store = read_store(db_path)
    try:
        buffer = io.StringIO()
        _write(buffer, correction_rows(store, session_id))
        return buffer.getvalue()
    finally:
        store.close()

"""Exports of a session as training data: the FACT CSV of what the robot did, and the corrections file.

Corrections (docs/DATA.md): one row per operator or server decision, plus one per
proposal nobody decided on (superseded), with what the policy proposed (primitive,
OTP, probabilities) beside what was done, so a model can be retrained on the
operator's corrections.
"""

from __future__ import annotations

import csv
import io
import json
import tempfile
from pathlib import Path

from policy.fact_csv import HeaderStyle, write_fact_csv
from policy.fact_schema import HandoverType, Quality
from policy.fact_session import FactSession
from server.fact_io import export_fact_file, load_fact_session
from server.recorder import read_store
from server.store import Store

CORRECTION_COLUMNS = (
    "session_id", "time_s", "created_at", "decision_point", "proposal_id", "proposed_primitive", "proposed_otp",
    "confidence", "probabilities", "model_version", "mode", "action", "actor", "executed_primitive", "executed_otp",
    "reaction_time_s", "corrected", "prediction",
)  # fmt: skip
AGREES = {"approve", "auto_execute"}  # the operator (or the grace period) accepted the proposal as it was


def correction_rows(store: Store, session_id: int) -> list[dict]:
    store.session(session_id)  # StoreError for an unknown session
    cur = store.db.execute(
        "SELECT d.session_id, d.time_s, d.created_at, p.decision_point, d.proposal_id, d.proposed_primitive, d.proposed_otp,"
        " p.confidence, p.probabilities, p.model_version, json_extract(d.details, '$.mode'), d.action, d.actor,"
        " d.executed_primitive, d.executed_otp, d.reaction_time_s, d.details"
        " FROM decisions d LEFT JOIN proposals p ON p.id = d.proposal_id WHERE d.session_id = ?"
        " UNION ALL SELECT p.session_id, p.time_s, p.created_at, p.decision_point, p.id, p.primitive, p.otp, p.confidence,"
        " p.probabilities, p.model_version, p.mode, p.status, 'server', NULL, NULL, NULL, '{}'"
        " FROM proposals p WHERE p.session_id = ? AND NOT EXISTS (SELECT 1 FROM decisions d WHERE d.proposal_id = p.id)"
        " ORDER BY 3",
        [session_id, session_id],
    )
    rows = []
    for values in cur.fetchall():
        row = dict(zip(CORRECTION_COLUMNS[:-2], values[:-1]))
        details = json.loads(values[-1] or "{}")
        row["decision_point"] = row["decision_point"] or details.get("decision_point")
        row["corrected"] = int(row["proposal_id"] is not None and row["action"] not in AGREES)
        row["prediction"] = json.dumps(details.get("prediction", {}), separators=(",", ":"))
        rows.append(row)
    return rows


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


def export_session(store: Store, session_id: int, out: str | Path, header: HeaderStyle | str = HeaderStyle.QUIRKY,
                   corrections: str | Path | None = None) -> tuple[Path, Path]:  # fmt: skip
    """FACT CSV (labels included) and the corrections file (default: `<out stem>.corrections.csv`)."""
    out = Path(out)
    if store.session(session_id)["source"] == "live":
        session = with_annotations(store, session_id, load_fact_session(store, session_id))
        out.parent.mkdir(parents=True, exist_ok=True)
        write_fact_csv(session, out, header=header)
    else:
        export_fact_file(store, session_id, out, header=header)
    target = Path(corrections) if corrections else out.with_name(out.stem + ".corrections.csv")
    return out, write_corrections(store, session_id, target)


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

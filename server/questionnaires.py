"""Questionnaires on the participant's tablet: the open one (in memory, one per server), answers stored
per participant, session and stage (table `questionnaire_answers`), exported as CSV.

Opening holds the session's robot (a HOLD command recorded as the operator's decision) and starts the
Questionnaire pause stage; closing leaves the robot held: the operator resumes it.
"""

from __future__ import annotations

import csv
import io
import time
from dataclasses import dataclass, field

from server.control import ActionError
from server.instruments import Instrument, instruments
from server.store import Store

STAGES_OUTSIDE = ("before", "end")


@dataclass
class OpenQuestionnaire:
    session_id: int
    stage: str  # the task stage it follows, or before / end
    instrument_ids: list[str]
    opened_at: float
    opened_by: str
    answered: set[tuple[str, str]] = field(default_factory=set)  # (instrument, scale) submitted

    def instruments(self) -> list[Instrument]:
        known = instruments()
        return [known[i] for i in self.instrument_ids]


def default_instruments(stage: str) -> list[str]:
    when = stage if stage in STAGES_OUTSIDE else "stage"
    return [i.id for i in instruments().values() if i.when == when]


def check_instruments(ids: list[str]) -> None:
    known = instruments()
    unknown = [i for i in ids if i not in known]
    if unknown:  # 404: a well-formed id that names no instrument file
        raise ActionError(404, f"no instrument {', '.join(unknown)}; known: {', '.join(known)}")
    if not ids:
        raise ActionError(422, "no instrument to show")


def check_answers(instrument_id: str, scale_id: str, values: dict[str, int]) -> None:
    known = instruments()
    if instrument_id not in known:
        raise ActionError(422, f"unknown instrument {instrument_id!r}")
    try:
        scale = known[instrument_id].scale(scale_id)
    except ValueError as exc:
        raise ActionError(422, str(exc)) from None
    items = {i.id for i in scale.items}
    extra = sorted(set(values) - items)
    missing = sorted(items - set(values))
    if extra or missing:
        raise ActionError(
            422,
            f"scale {scale_id!r}: "
            + "; ".join(
                part
                for part in (
                    f"unknown item(s) {', '.join(extra)}" if extra else "",
                    f"unanswered item(s) {', '.join(missing)}" if missing else "",
                )
                if part
            ),
        )
    bad = [k for k, v in values.items() if not 1 <= v <= scale.points]
    if bad:
        raise ActionError(
            422, f"scale {scale_id!r}: answers must be 1..{scale.points} ({', '.join(sorted(bad))})"
        )


def store_answers(
    store: Store, q: OpenQuestionnaire, instrument_id: str, scale_id: str, values: dict[str, int], author: str
) -> int:
    """Durable writer: one row per item; returns how many."""
    row = store.db.execute("SELECT participant_id FROM sessions WHERE id = ?", [q.session_id]).fetchone()
    if row is None:
        raise ActionError(404, f"no session {q.session_id}")
    now = time.time()
    for item, value in values.items():
        store.conn.execute(
            "INSERT INTO questionnaire_answers (session_id, participant_id, stage, instrument, scale, item, value,"
            " author, answered_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
            [q.session_id, row[0], q.stage, instrument_id, scale_id, item, float(value), author, now],
        )
    return len(values)


EXPORT_COLUMNS = (
    "session",
    "participant",
    "condition",
    "stage",
    "instrument",
    "scale",
    "item",
    "reverse",
    "value",
    "author",
    "answered_at",
)


def answers_csv(store: Store, session_ids: list[int] | None = None) -> str:
    """Every answer (newest per session, stage and item), one CSV row each; `reverse` says the item is
    reverse-scored (the value is as given, not mirrored)."""
    where, params = "", []
    if session_ids:
        where = f"WHERE a.session_id IN ({', '.join('?' * len(session_ids))})"
        params = list(session_ids)
    rows = store.db.execute(
        "SELECT a.session_id, p.code, s.condition, a.stage, a.instrument, a.scale, a.item, a.value, a.author,"
        " a.answered_at FROM questionnaire_answers a JOIN sessions s ON s.id = a.session_id LEFT JOIN"
        " participants p ON p.id = a.participant_id"
        f" JOIN (SELECT max(id) id FROM questionnaire_answers GROUP BY session_id, stage, instrument, scale, item) n"
        f" ON n.id = a.id {where} ORDER BY a.session_id, a.id",
        params,
    ).fetchall()
    reverse = {
        (i.id, s.id, it.id): it.reverse for i in instruments().values() for s in i.scales for it in s.items
    }
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(EXPORT_COLUMNS)
    for sid, code, condition, stage, inst, scale, item, value, author, at in rows:
        flag = reverse.get((inst, scale, item))
        writer.writerow(
            [
                sid,
                code or "",
                condition,
                stage,
                inst,
                scale,
                item,
                "" if flag is None else int(flag),
                f"{value:g}",
                author,
                f"{at:.3f}",
            ]
        )
    return buffer.getvalue()

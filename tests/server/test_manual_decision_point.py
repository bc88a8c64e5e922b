"""A manual primitive with no proposal records the decision point the robot was at, and retraining reads it.

The live server's real LiveSession on a real study-record file (fake command
link), then `server.training_data` and `policy.retrain` on what it wrote.
"""

from __future__ import annotations

import json
import sqlite3

import numpy as np
import pytest

from policy.decision_log import DecisionLog, LoggedDecision
from policy.fact_schema import Otp
from policy.retrain import Source, session_labels
from policy.vocabulary import Primitive
from server.api_models import Mode
from server.store import open_store
from server.training_data import _decisions, decision_log
from tests.policy.fake_sessions import EPISODE_ROWS, LEAD_IN_ROWS, TRANSFER_START_OFFSET, make_session
from tests.server.live_fakes import AT_PARTICIPANT, AT_STORAGE, Rig, make_settings, run


@pytest.fixture
def rig(tmp_path):
    rig = Rig(make_settings(tmp_path))
    yield rig
    rig.close()


def _details(rig: Rig) -> list[tuple[str, str, dict]]:
    rig.recorder.flush()
    with sqlite3.connect(rig.settings.database) as conn:
        rows = conn.execute(
            "SELECT action, executed_primitive, details FROM decisions ORDER BY id"
        ).fetchall()
    return [(a, p, json.loads(d)) for a, p, d in rows]


def test_manual_primitive_records_the_robots_decision_point(rig):
    rig.live.mode = Mode.TELEOP  # no proposals: every primitive is the operator's
    rig.feed(6, **AT_STORAGE)
    run(rig.live.manual("tab1", Primitive.APPROACH, Otp.LEFT))
    rig.feed(3, **AT_PARTICIPANT)
    run(rig.live.manual("tab1", Primitive.REACH, Otp.LEFT))
    rig.live.state = None  # nothing known about the robot: no point to name
    run(rig.live.manual("tab1", Primitive.RETRACT, None))
    manual = [(p, d["decision_point"]) for a, p, d in _details(rig) if a == "manual"]
    assert manual == [("APPROACH", "START_EPISODE"), ("REACH", "START_TRANSFER"), ("RETRACT", None)]

    store = open_store(rig.settings.database)
    try:
        logged = [d for d in _decisions(store, rig.live.session_id) if d.action == "manual"]
    finally:
        store.close()
    assert [(d.decision_point, d.point) for d in logged] == [
        ("START_EPISODE", "START_EPISODE"),
        ("START_TRANSFER", "START_TRANSFER"),
        (None, "TRANSFER_COMPLETE"),
    ]


def test_a_manual_primitive_of_another_point_is_not_that_points_missed_positive():
    """RETRACT commanded by hand while the robot waited at START_TRANSFER skipped the reach: no transfer_start "go"."""
    session = make_session("p3_live", 2, otps=[Otp.MIDDLE, Otp.MIDDLE])
    row = LEAD_IN_ROWS + EPISODE_ROWS + TRANSFER_START_OFFSET
    t = float(session.time[row])
    reach = LoggedDecision(
        time_s=t, action="manual", decision_point="START_TRANSFER", executed_primitive="REACH"
    )
    retract = LoggedDecision(
        time_s=t, action="manual", decision_point="START_TRANSFER", executed_primitive="RETRACT"
    )
    missed = {}
    for name, d in (("reach", reach), ("retract", retract)):
        labels = session_labels(DecisionLog(session, [d]), 0, "transfer_start")
        missed[name] = int(np.sum(labels.source == Source.MISSED))
    assert missed["reach"] > 0 and missed["retract"] == 0


def test_decision_log_of_a_live_session_carries_the_manual_point(rig):
    rig.live.mode = Mode.TELEOP
    for _ in range(3):
        rig.feed(5, **AT_STORAGE)
        rig.live.tick()  # FACT rows at 10 Hz need the clock to move on
    run(rig.live.manual("tab1", Primitive.APPROACH, Otp.MIDDLE))
    rig.recorder.flush()
    store = open_store(rig.settings.database)
    try:
        frames = store.db.execute(
            "SELECT count(*) FROM frames WHERE session_id = ?", [rig.live.session_id]
        ).fetchone()[0]
        assert frames > 0
        log = decision_log(store, rig.live.session_id)
    finally:
        store.close()
    assert [(d.action, d.decision_point) for d in log.decisions] == [("manual", "START_EPISODE")]

"""The report's numbers against values computed by hand from tests/report/hand_record.py."""

import pytest

from server.report.record import load_record
from server.report.tables import (
    models_table,
    observer_errors_table,
    otp_fifths_table,
    study_table,
    timing_errors,
    timing_table,
    workload_table,
)
from tests.report.hand_record import build


@pytest.fixture
def record(tmp_path):
    store = build(tmp_path / "study.db")
    try:
        yield load_record(store)
    finally:
        store.close()


def _by(table, key):
    return {r[table.columns[0]]: r for r in table.rows} if key is None else {r[key]: r for r in table.rows}


def test_study_table_by_session_and_condition(record):
    s = _by(study_table(record, "session"), None)["1"]
    assert (s["episodes"], s["labelled"]) == (5, 4)  # episode 4 has no label
    assert s["bad_pct"] == pytest.approx(50.0)  # episode 1 and episode 2's newest revision
    assert (s["type_robot_to_human_pct"], s["type_human_to_robot_pct"], s["type_both_pct"]) == pytest.approx(
        (60, 20, 20)
    )
    assert (s["otp_left_pct"], s["otp_middle_pct"], s["otp_right_pct"]) == pytest.approx((60, 20, 20))
    assert s["episode_length_s"] == pytest.approx(100.0)
    assert s["pause_work_s"] == pytest.approx(75 / 4)  # episode 3 has none
    assert s["pause_storage_s"] == pytest.approx(30.0)
    t = _by(study_table(record, "condition"), None)["teleop"]
    assert (t["bad_pct"], t["episode_length_s"], t["pause_work_s"], t["pause_storage_s"]) == pytest.approx(
        (50, 140, 35, 47.5)
    )
    assert set(_by(study_table(record, "participant"), None)) == {"P01", "P02"}


def test_otp_accuracy_by_fifth(record):
    row = _by(otp_fifths_table(record), None)["assist"]
    # five episodes, one per fifth: kept in episodes 0 and 2, changed in 4; the rejection is no OTP decision
    assert [row[f"fifth_{i}_pct"] for i in range(1, 6)] == [100.0, None, 100.0, None, 0.0]
    assert row["decisions"] == 3


def test_timing_errors_policy_minus_operator(record):
    errors = [(t.episode, t.primitive, t.error_s) for t in timing_errors(record[0])]
    assert errors == [
        (0, "REACH", -2.0),
        (1, "REACH", -10.0),
        (2, "REACH", -1.0),
        (3, "APPROACH", -1.5),
        (4, "REACH", -4.0),
    ]
    rows = {(r["condition"], r["primitive"]): r for r in timing_table(record).rows}
    reach = rows[("assist", "REACH")]
    assert (reach["operator_starts"], reach["missed"]) == (4, 0)
    assert (reach["median_error_s"], reach["mean_error_s"]) == pytest.approx((-3.0, -4.25))
    assert (rows[("teleop", "REACH")]["operator_starts"], rows[("teleop", "REACH")]["missed"]) == (1, 1)


def test_workload(record):
    w = _by(workload_table(record, "session"), None)["1"]
    assert (
        w["proposals"],
        w["approvals"],
        w["otp_corrections"],
        w["rejections"],
        w["vetoes"],
        w["manual"],
    ) == (5, 2, 1, 1, 0, 2)
    assert w["expired"] == 1 and w["auto_executed"] == 0
    assert w["proposals_per_min"] == pytest.approx(0.5)  # 5 proposals in the session's 600 s
    assert (w["reaction_median_s"], w["reaction_mean_s"]) == pytest.approx((2.5, 2.5))


def test_observer_errors_and_models(record):
    e = _by(observer_errors_table(record), None)
    assert (e["assist"]["episodes"], e["assist"]["unlabelled"]) == (5, 1)
    assert [
        e["assist"][k] for k in ("timing_early", "timing_late", "wrong_location", "no_reaction", "other")
    ] == [1, 1, 1, 0, 0]
    assert e["teleop"]["no_reaction"] == 1
    models = [(r["session"], r["model_version"], r["predictions"]) for r in models_table(record).rows]
    assert models == [(1, "m1", 3), (1, "m2", 2)]

"""`handover-console report` and `export-questionnaires` on the hand-built record (real SQLite file)."""

import csv
import subprocess
import sys

import pytest

from server.cli import main
from server.questionnaires import OpenQuestionnaire, store_answers
from tests.report.hand_record import build


@pytest.fixture
def db(tmp_path):
    path = tmp_path / "study.db"
    store = build(path)
    q = OpenQuestionnaire(1, "Assembly", ["perception"], 0.0, "op")
    store_answers(store, q, "perception", "safety", {"sa1": 4, "sa2": 2, "sa3": 1}, "tablet")
    store_answers(
        store, q, "perception", "safety", {"sa1": 5, "sa2": 2, "sa3": 1}, "tablet"
    )  # changed: newest counts
    store.close()
    return path


def test_report_writes_html_png_csv(db, tmp_path):
    out = tmp_path / "report"
    assert main(["report", "--db", str(db), "--out", str(out)]) == 0
    names = {p.name for p in out.iterdir()}
    assert {
        "index.html",
        "study_by_session.csv",
        "otp_by_fifth.csv",
        "timing.csv",
        "workload_by_condition.csv",
        "observer_errors.csv",
        "models.csv",
        "bayes_counts.csv",
        "anova_durations.csv",
        "scale_scores.csv",
        "wilcoxon_scales.csv",
        "timing_errors.png",
        "otp_by_fifth.png",
        "episode_length.png",
    } <= names
    assert (out / "timing_errors.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = list(csv.DictReader((out / "study_by_condition.csv").open()))
    assert {r["condition"]: r["bad_pct"] for r in rows} == {"assist": "50", "teleop": "50"}
    scores = list(csv.DictReader((out / "scale_scores.csv").open()))
    assert [(r["stage"], r["scale"], float(r["score"])) for r in scores] == [
        ("Assembly", "safety", pytest.approx(4.0))
    ]
    html = (out / "index.html").read_text()
    assert "User-study table by condition" in html and 'src="timing_errors.png"' in html
    counts = list(csv.DictReader((out / "bayes_counts.csv").open()))
    assert {r["metric"] for r in counts} >= {"episodes per hour"}


def test_report_selectors_and_errors(db, tmp_path, capsys):
    assert main(["report", "P02", "--db", str(db), "--out", str(tmp_path / "r")]) == 0
    rows = list(csv.DictReader((tmp_path / "r" / "study_by_session.csv").open()))
    assert [r["session"] for r in rows] == ["2"]
    with pytest.raises(SystemExit, match="report: error: no session, participant or condition 'P99'"):
        main(["report", "P99", "--db", str(db), "--out", str(tmp_path / "r")])
    with pytest.raises(SystemExit, match="no study database at"):
        main(["report", "--db", str(tmp_path / "none.db"), "--out", str(tmp_path / "r")])
    (tmp_path / "file").write_text("x")
    with pytest.raises(SystemExit, match="exists and is not a folder"):
        main(["report", "--db", str(db), "--out", str(tmp_path / "file")])


def test_export_questionnaires_csv(db, tmp_path):
    out = tmp_path / "answers.csv"
    result = subprocess.run(
        [sys.executable, "-m", "server.cli", "export-questionnaires", "--db", str(db), "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 0, result.stderr
    rows = list(csv.DictReader(out.open()))
    assert [(r["participant"], r["stage"], r["item"], r["value"], r["reverse"]) for r in rows] == [
        ("P01", "Assembly", "sa1", "5", "0"),
        ("P01", "Assembly", "sa2", "2", "0"),
        ("P01", "Assembly", "sa3", "1", "1"),
    ]


def test_shadow_table_from_a_hand_made_shadow_report():
    import numpy as np

    from policy.shadow import PointSummary, ShadowReport
    from server.report.shadow_timing import shadow_table

    point = PointSummary(decisions=4, agree=2, early=1, late=0, missed=1, errors_s=[-1.0, 0.1, -0.1])
    table = shadow_table(ShadowReport("m1", ["s1"], 0.5, {"START_EPISODE": point}, np.zeros((3, 3)), []))
    row = table.rows[0]
    assert (row["decisions"], row["agree_pct"], row["early"], row["missed"]) == (4, 50.0, 1, 1)
    assert row["median_error_s"] == pytest.approx(-0.1)
    assert "model m1" in table.title


@pytest.mark.slow
def test_report_with_model_replays_a_simulated_session(tmp_path):
    """synth -> import -> report --model: the shadow table is policy.shadow's own figures for that session."""
    from policy.bundle import load_bundle
    from policy.shadow import shadow_evaluate
    from server.store import open_existing_store
    from server.training_data import decision_logs

    db, out = tmp_path / "sim.db", tmp_path / "report"
    assert main(["synth", "--participants", "1", "--minutes", "2", "--out", str(tmp_path / "synth")]) == 0
    assert main(["import", str(next((tmp_path / "synth").glob("*.csv"))), "--db", str(db)]) == 0
    model = "policy/bundles/default"
    assert main(["report", "--db", str(db), "--out", str(out), "--model", model]) == 0
    rows = list(csv.DictReader((out / "shadow_timing.csv").open()))
    store = open_existing_store(db)
    try:
        expected = shadow_evaluate(load_bundle(model), decision_logs(store, ["1"]), late_slack_s=3.0)
    finally:
        store.close()
    assert {r["decision_point"]: int(r["decisions"]) for r in rows} == {
        k: p.decisions for k, p in expected.points.items()
    }
    assert sum(int(r["decisions"]) for r in rows) >= 3
    assert (out / "shadow_timing.png").read_bytes()[:4] == b"\x89PNG"
    with pytest.raises(SystemExit, match="--model 'nope': neither a bundle folder"):
        main(["report", "--db", str(db), "--out", str(out), "--model", "nope"])

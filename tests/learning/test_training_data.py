"""The study record -> decision logs -> `train --from-db`, `shadow` and `personalise` on a real SQLite file."""

from __future__ import annotations

import json
import time

import pytest

from policy.bundle import load_bundle
from policy.fact_schema import Otp
from policy.labels import key_times
from policy.train import PRESETS, TrainPreset
from server.cli import main
from server.fact_io import ensure_participant, insert_frames
from server.store import StoreError, open_store
from server.training_data import decision_logs, participant_logs, resolve_sessions
from tests.policy.fake_sessions import make_session

OTPS = [Otp.MIDDLE, Otp.LEFT, Otp.MIDDLE, Otp.LEFT, Otp.MIDDLE, Otp.LEFT]


def _live_session(store, code: str, seed: int) -> tuple[int, object]:
    """A recorded assist session: frames, one approved proposal, one rejected, an OTP change, a manual retract."""
    session = make_session(f"{code}_live", len(OTPS), seed=seed, otps=OTPS)
    now = time.time()
    with store.db.atomic():
        pid = ensure_participant(store, code)
        sid = store.db.execute(
            "INSERT INTO sessions (participant_id, condition, robot_id, model_version, started_at)"
            " VALUES (?, 'assist', 'fetch1', 'hc-generic', ?)",
            [pid, now],
        ).lastrowid
        insert_frames(store, sid, session)
        keys = key_times(session)
        t = session.time

        def proposal(
            pid_: str, time_s: float, point: str, primitive: str, otp: str | None, status: str
        ) -> None:
            store.db.execute(
                "INSERT INTO proposals (id, session_id, created_at, time_s, decision_point, primitive, otp, mode, status)"
                " VALUES (?, ?, ?, ?, ?, ?, ?, 'assist', ?)",
                [f"{code}-{pid_}", sid, now, time_s, point, primitive, otp, status],
            )

        def decision(time_s: float, action: str, proposal_id: str | None, **cols) -> None:
            store.db.execute(
                "INSERT INTO decisions (session_id, proposal_id, created_at, time_s, actor, action, proposed_otp,"
                " executed_primitive, executed_otp, details) VALUES (?, ?, ?, ?, 'op1', ?, ?, ?, ?, ?)",
                [
                    sid,
                    proposal_id and f"{code}-{proposal_id}",
                    now,
                    time_s,
                    action,
                    cols.get("proposed_otp"),
                    cols.get("executed_primitive"),
                    cols.get("executed_otp"),
                    json.dumps(cols.get("details", {})),
                ],
            )

        proposal("a", t[keys.episode_start[0]] - 0.4, "START_EPISODE", "APPROACH", "MIDDLE", "executed")
        decision(
            t[keys.episode_start[0]], "approve", "a", executed_primitive="APPROACH", executed_otp="MIDDLE"
        )
        proposal("b", 3.0, "START_EPISODE", "APPROACH", "MIDDLE", "rejected")
        decision(3.6, "reject", "b")
        proposal("c", t[keys.transfer_start[1]] - 0.5, "START_TRANSFER", "REACH", "MIDDLE", "executed")
        decision(
            t[keys.transfer_start[1]],
            "change_otp",
            "c",
            proposed_otp="MIDDLE",
            executed_primitive="REACH",
            executed_otp="LEFT",
        )
        decision(t[keys.transfer_complete[2]], "manual", None, executed_primitive="RETRACT")
        for revision, quality in ((1, "GOOD"), (2, "BAD")):  # the observer changed their mind: BAD counts
            store.db.execute(
                "INSERT INTO annotations (session_id, episode, revision, quality, errors, author, created_at)"
                " VALUES (?, 3, ?, ?, '[\"timing_late\"]', 'obs', ?)",
                [sid, revision, quality, now],
            )
    return sid, session


@pytest.fixture
def db(tmp_path):
    path = tmp_path / "study.db"
    store = open_store(path)
    _live_session(store, "p1", 1)
    _live_session(store, "p2", 2)
    store.close()
    return path


def test_participant_logs_learn_only_from_the_episodes_that_ended(db):
    store = open_store(db)  # both sessions are still open (no ended_at): nothing has ended yet
    with pytest.raises(StoreError, match="participant 'p1' has no finished episode"):
        participant_logs(store, "p1")
    for number, end in ((0, 5.0), (1, 10.0), (2, None)):  # episode 2 is under way
        store.db.execute(
            "INSERT INTO episodes (session_id, number, start_time_s, end_time_s) VALUES (1, ?, ?, ?)",
            [number, number * 5.0, end],
        )
    logs, limits = participant_logs(store, "p1")
    assert [log.name for log in logs] == ["db:1"] and limits == [2]
    store.db.execute("UPDATE sessions SET ended_at = ? WHERE id = 1", [time.time()])
    assert participant_logs(store, "p1")[1] == [None]  # an ended session: every episode
    assert participant_logs(store, "p1", ["1"])[1] == [None]
    with pytest.raises(StoreError, match=r"session\(s\) 2 are not sessions of participant 'p1'"):
        participant_logs(store, "p1", ["1-2"])
    with pytest.raises(StoreError, match="no participant 'p9'"):
        participant_logs(store, "p9")
    store.close()


def test_decision_logs_join_proposals_and_the_newest_annotation(db):
    store = open_store(db)
    logs = decision_logs(store, ["p1"])
    assert [log.name for log in logs] == ["db:1"]
    log = logs[0]
    assert log.participant == "p1" and log.model_version == "hc-generic"
    by_action = {d.action: d for d in log.decisions}
    assert by_action["reject"].point == "START_EPISODE" and by_action["reject"].policy_time_s == 3.0
    assert (
        by_action["change_otp"].executed_otp == "LEFT" and by_action["change_otp"].point == "START_TRANSFER"
    )
    assert by_action["manual"].proposal_id is None and by_action["manual"].point == "TRANSFER_COMPLETE"
    assert log.annotations[3].quality == "BAD" and log.annotations[3].errors == ("timing_late",)
    assert len(log.session) == len(make_session("x", len(OTPS), otps=OTPS))
    assert resolve_sessions(store, ["1-2"]) == [1, 2]
    with pytest.raises(StoreError, match="no session or participant 'p9'"):
        resolve_sessions(store, ["p9"])


@pytest.fixture
def tiny_preset(monkeypatch):
    """Two epochs: the test is about provenance and labels, not accuracy (keeps the file fast on 2 shared cores)."""
    monkeypatch.setitem(
        PRESETS, "fast", TrainPreset("fast", learning_rate=3e-3, batch_size=256, max_epochs=2, patience=1)
    )


def test_train_from_db_records_parent_sessions_and_label_sources(db, tmp_path, capsys, tiny_preset):
    out = tmp_path / "retrained"
    assert main(["train", "--from-db", "--db", str(db), "--out", str(out), "--quiet", "--threads", "1"]) == 0
    printed = capsys.readouterr().out
    assert "learning from 2 session(s): db:1, db:2" in printed
    bundle = load_bundle(out)
    data = bundle.manifest.training_data
    assert data["sessions"] == ["db:1", "db:2"] and data["participants"] == ["p1", "p2"]
    assert data["label_sources"]["episode_start"]["rejected"] == 10  # 5 vote-window rows x 2 sessions
    assert data["label_sources"]["otp"]["otp_change"] == 100
    assert data["label_sources"]["transfer_complete"]["missed"] == 100
    child = tmp_path / "child"
    assert (
        main(
            [
                "train",
                "--from-db",
                "--db",
                str(db),
                "--sessions",
                "2",
                "--base",
                str(out),
                "--out",
                str(child),
                "--quiet",
                "--threads",
                "1",
            ]
        )
        == 0
    )
    assert load_bundle(child).manifest.parent_version == bundle.version
    store = open_store(db)
    rows = store.db.execute("SELECT version, parent FROM models ORDER BY created_at").fetchall()
    assert rows == [(bundle.version, None), (load_bundle(child).version, bundle.version)]

    # The new version can be shadow-evaluated on the same record, by version id.
    assert (
        main(
            [
                "shadow",
                bundle.version,
                "--db",
                str(db),
                "--sessions",
                "p1",
                "--json",
                str(tmp_path / "s.json"),
            ]
        )
        == 0
    )
    report = json.loads((tmp_path / "s.json").read_text())
    assert report["decision_points"]["START_EPISODE"]["decisions"] == len(OTPS)
    assert report["decision_points"]["START_EPISODE"]["rejected_replayed"] == 1

    personal = tmp_path / "p1-personal"
    personalise = [
        "personalise",
        "--base",
        str(out),
        "--out",
        str(personal),
        "--participant",
        "p1",
        "--db",
        str(db),
        "--before-episode",
        "4",
        "--max-seconds",
        "2",
    ]
    # The console's selection (server.training_data.participant_logs): p1's session is still open and no
    # episode of it has ended, so there is nothing to learn from yet.
    with pytest.raises(SystemExit, match="participant 'p1' has no finished episode"):
        main(personalise)
    store.db.execute("UPDATE sessions SET ended_at = ? WHERE id = 1", [time.time()])
    assert main(personalise) == 0
    manifest = load_bundle(personal).manifest
    assert manifest.parent_version == bundle.version
    assert manifest.training_data["participant"] == "p1" and manifest.training_data["before_episode"] == [4]
    assert store.db.execute("SELECT count(*) FROM models WHERE participant_id IS NOT NULL").fetchone()[0] == 1


def test_train_from_db_errors_are_clear(tmp_path):
    with pytest.raises(SystemExit, match="no database at"):
        main(["train", "--from-db", "--db", str(tmp_path / "none.db"), "--out", str(tmp_path / "o")])
    with pytest.raises(SystemExit, match="do not also give DATA"):
        main(["train", "some.csv", "--from-db", "--out", str(tmp_path / "o")])

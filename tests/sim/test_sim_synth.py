"""FACT synthesis: reproducible bytes, files that read back, key times that match the hidden truth."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from policy.fact_csv import read_fact_csv
from policy.fact_schema import CLEAN_HEADER_LINE, QUIRKY_HEADER_LINE, ArmStatus, BaseStatus, Status
from robot_bridge.sim.synth import synthesize
from server.cli import main


def _changes_to(codes: np.ndarray, value: int, where: np.ndarray | None = None) -> list[int]:
    """Rows where a categorical column becomes `value` (optionally only where `where` holds)."""
    hits = (codes[1:] == value) & (codes[:-1] != value)
    if where is not None:
        hits &= where[1:]
    return [int(i) + 1 for i in np.flatnonzero(hits)]


def test_same_seed_gives_the_same_bytes_and_another_seed_does_not(tmp_path):
    a = synthesize(participants=2, minutes=1.5, out_dir=tmp_path / "a", seed=7, progress=False)
    b = synthesize(participants=2, minutes=1.5, out_dir=tmp_path / "b", seed=7, progress=False, workers=1)
    c = synthesize(participants=1, minutes=1.5, out_dir=tmp_path / "c", seed=8, progress=False)
    assert [p.name for p in a] == ["p01_sim.csv", "p02_sim.csv"]
    for x, y in zip(a, b):
        assert x.read_bytes() == y.read_bytes()
        assert x.with_suffix(".truth.json").read_bytes() == y.with_suffix(".truth.json").read_bytes()
    assert a[0].read_bytes() != c[0].read_bytes()


@pytest.fixture(scope="module")
def session_and_truth(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth")
    (path,) = synthesize(participants=1, minutes=9, out_dir=out, seed=3, progress=False)
    return path, read_fact_csv(path), json.loads(path.with_suffix(".truth.json").read_text())


def test_key_times_in_the_file_match_the_hidden_truth(session_and_truth):
    _, session, truth = session_and_truth
    status, arm, base = session.codes("status"), session.codes("arm status"), session.codes("base status")
    episode_starts = _changes_to(base, BaseStatus.TO_PARTICIPANT.code)
    transfer_starts = _changes_to(arm, ArmStatus.REACHING.code, status != Status.OPERATOR_HANDOVER.code)
    transfer_completes = _changes_to(arm, ArmStatus.TUCKING.code, status == Status.PARTICIPANT_HANDOVER.code)
    acted = [e for e in truth["episodes"] if e["start"]["action"] is not None]
    assert len(acted) >= 3
    assert episode_starts == [round(e["start"]["action"] * 10) for e in acted]
    assert transfer_starts == [round(e["transfer"]["action"] * 10) for e in acted if e["transfer"]["action"]]
    assert transfer_completes == [
        round(e["complete"]["action"] * 10) for e in acted if e["complete"]["action"]
    ]
    for e in acted:  # the teleoperator acted on cues that came before
        assert e["start"]["cue_onset"] < e["start"]["action"]


def test_every_column_is_filled_within_its_documented_range(session_and_truth):
    path, s, truth = session_and_truth
    assert path.read_bytes().split(b"\r\n", 1)[0].decode() == QUIRKY_HEADER_LINE
    assert len(s) == 9 * 600 and s.time[-1] == 0.1 * (len(s) - 1)
    assert (s.categories[:, [0, 3, 4, 5]] >= 0).all()  # status, arm, base, OTP never N/A
    for name in ("base (linear)", "base (angular)", "arm (linear)"):
        assert np.abs(s.values(name)).max() <= 1.0
        assert np.abs(s.values(name)).max() > 0.1
    assert ((s.values("base (x)") > -2.5) & (s.values("base (x)") <= 0)).all()
    assert (np.abs(s.values("base (theta)")) < math.pi).all()
    assert ((s.values("gripper (x)") >= 0) & (s.values("gripper (x)") < 0.9)).all()
    emotions = s.numeric[:, 20:40]
    scores = np.concatenate([emotions[:, :8], emotions[:, 10:18]], axis=1)
    assert ((scores > -60) & (scores <= 0)).all() and (np.abs(emotions[:, [8, 9, 18, 19]]) <= 1).all()
    pose = s.pose.reshape(len(s), 25, 4)
    assert (np.abs(pose[:, :, :3]) <= 1).all() and ((pose[:, :, 3] >= 0) & (pose[:, :, 3] <= 1)).all()
    assert pose[:, :, 0].std() > 0.05
    # Quality and type: one label per episode, matching the truth's outcomes.
    for outcome in truth["outcomes"]:
        rows = s.episode == outcome["episode"]
        assert {s.category("handover quality", int(i)).value for i in np.flatnonzero(rows)} == {
            outcome["quality"]
        }
        assert {s.category("handover type", int(i)).value for i in np.flatnonzero(rows)} == {outcome["type"]}


def test_truth_sidecar_has_profile_preferences_and_cues(session_and_truth):
    _, _, truth = session_and_truth
    assert truth["profile"]["code"] == "p01"
    assert len(truth["preference_by_minute"]) >= 9
    assert {"cue_onset", "ready", "action"} <= set(truth["episodes"][0]["start"])
    assert all(o["quality"] in ("GOOD", "BAD") for o in truth["outcomes"])


def test_cli_writes_a_clean_header_on_request(tmp_path, capsys):
    assert (
        main(["synth", "--participants", "1", "--minutes", "0.5", "--out", str(tmp_path), "--clean-header"])
        == 0
    )
    assert (tmp_path / "p01_sim.csv").read_bytes().split(b"\r\n", 1)[0].decode() == CLEAN_HEADER_LINE
    assert "wrote 1 sessions" in capsys.readouterr().out


def test_cli_reports_bad_arguments_clearly(tmp_path):
    with pytest.raises(SystemExit, match="synth: error: participants must be at least 1"):
        main(["synth", "--participants", "0", "--out", str(tmp_path)])


def test_status_follows_the_robot_through_each_episode(session_and_truth):
    # The base drives to the participant during TO PARTICIPANT and back during TO OPERATOR; `status`
    # and `base status` share those texts, so a mix-up of the two enums' codes shows here.
    _, session, _ = session_and_truth
    status, base = session.codes("status"), session.codes("base status")
    to_participant = base == BaseStatus.TO_PARTICIPANT.code
    to_operator = base == BaseStatus.TO_OPERATOR.code
    assert to_participant.any() and to_operator.any()
    assert (status[to_participant] == Status.TO_PARTICIPANT.code).mean() > 0.95
    assert (status[to_operator] == Status.TO_OPERATOR.code).mean() > 0.95

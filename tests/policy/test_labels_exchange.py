"""The `exchange` label rule on constructed pose sequences: "transfer complete" only after the withdrawal."""

from __future__ import annotations

import json

import numpy as np
import pytest

from policy.dataset import PolicyData
from policy.fact_schema import ArmStatus, BaseStatus, Status
from policy.fact_session import FactSession
from policy.keypoints import KEYPOINT_INDEX
from policy.label_exchange import FALLBACK_STEPS, exchange_rows, wrist_extension
from policy.labels import (
    EXCHANGE_LABELS,
    GO,
    PUBLISHED_LABELS,
    key_times,
    labels_for_preset,
    session_samples,
    timing_positives,
)
from tests.policy.fake_sessions import make_sessions

# One transfer: 20 rows waiting, 30 rows reaching, then at the OTP until the tuck at TUCK.
REACH, ARRIVE, TUCK, ROWS = 20, 50, 110, 140
SHOULDER_WIDTH = 0.5


def _set_point(pose: np.ndarray, rows, name: str, xyz, confidence: float = 0.9) -> None:
    i = 4 * KEYPOINT_INDEX[name]
    pose[rows, i : i + 3] = xyz
    pose[rows, i + 3] = confidence


def _transfer_session(
    withdraw_row: int | None, *, seen: bool = True, glitch_row: int | None = None
) -> FactSession:
    """The right wrist goes out toward the gripper during the reach, stays there, and comes back to the
    chest at `withdraw_row` (None: never); the left hand stays at the desk."""
    s = FactSession.empty("exchange", ROWS)
    s.categories[:, :] = -1
    s.codes("status")[:] = Status.PARTICIPANT_HANDOVER.code
    s.codes("base status")[:] = BaseStatus.STATIONARY.code
    arm = np.full(ROWS, ArmStatus.STATIONARY.code)
    arm[REACH:ARRIVE] = ArmStatus.REACHING.code
    arm[TUCK:] = ArmStatus.TUCKING.code
    s.codes("arm status")[:] = arm
    pose = s.pose
    if not seen:
        return s  # the detector saw no one: every value 0
    _set_point(pose, slice(None), "left_shoulder", (SHOULDER_WIDTH / 2, -0.2, -0.15))
    _set_point(pose, slice(None), "right_shoulder", (-SHOULDER_WIDTH / 2, -0.2, -0.15))
    _set_point(pose, slice(None), "left_wrist", (0.16, 0.3, -0.4))
    out = np.linspace(0.0, 1.0, ARRIVE - REACH)
    right = np.tile(np.array([-0.16, 0.3, -0.4]), (ROWS, 1))
    right[REACH:ARRIVE] += out[:, None] * np.array([0.1, -0.15, -0.35])
    right[ARRIVE:] += np.array([0.1, -0.15, -0.35])
    if withdraw_row is not None:
        right[withdraw_row:] = (-0.08, 0.05, -0.25)  # pulled back to the chest
    if glitch_row is not None:
        right[glitch_row] = (-0.08, 0.05, -0.25)  # one detector glitch while the hand is still out
    _set_point(pose, slice(None), "right_wrist", right)
    return s


def _positive_rows(session: FactSession, labels: str) -> np.ndarray:
    return np.flatnonzero(timing_positives(session, "transfer_complete", labels))


def test_extension_is_in_shoulder_widths_and_unseen_wrists_are_nan():
    s = _transfer_session(90)
    ext = wrist_extension(np.asarray(s.pose))
    assert ext[ARRIVE + 5, 1] > ext[REACH - 5, 1] > ext[95, 1]  # out at the gripper, then at the chest
    s.pose[10, 4 * KEYPOINT_INDEX["right_wrist"] + 3] = 0.0
    assert np.isnan(wrist_extension(np.asarray(s.pose))[10, 1])


@pytest.mark.parametrize("withdraw", [62, 85, 107])
def test_the_label_appears_after_the_withdrawal_never_before(withdraw):
    s = _transfer_session(withdraw, glitch_row=ARRIVE + 3)
    rows = _positive_rows(s, EXCHANGE_LABELS)
    assert len(rows) > 0
    assert rows.min() >= withdraw  # never before the hand came back
    assert rows.min() <= withdraw + 1  # the 3-row median costs at most one row
    assert rows.max() == TUCK - 1  # up to the tuck
    assert len(rows) <= 50
    published = _positive_rows(s, PUBLISHED_LABELS)
    assert published.tolist() == list(range(TUCK - 50, TUCK))  # the published rule is unchanged
    assert (
        exchange_rows(
            np.asarray(s.pose), key_times(s).transfer_start, key_times(s).transfer_complete
        ).fallbacks
        == 0
    )


def test_a_withdrawal_long_before_the_tuck_keeps_at_most_50_positives():
    s = _transfer_session(ARRIVE + 1)
    rows = _positive_rows(s, EXCHANGE_LABELS)
    assert rows.tolist() == list(range(TUCK - 50, TUCK))


@pytest.mark.parametrize("case", ["no keypoints", "hand never withdrawn"])
def test_without_a_visible_withdrawal_the_fallback_is_the_last_second_before_the_tuck(case):
    s = _transfer_session(None, seen=case == "hand never withdrawn")
    rows = _positive_rows(s, EXCHANGE_LABELS)
    assert rows.tolist() == list(range(TUCK - FALLBACK_STEPS, TUCK))
    keys = key_times(s)
    assert exchange_rows(np.asarray(s.pose), keys.transfer_start, keys.transfer_complete).fallbacks == 1


def test_the_rule_changes_transfer_complete_only():
    sessions = make_sessions(2, episodes=3)
    for s in sessions:
        for classifier in ("episode_start", "transfer_start", "otp"):
            a = session_samples(s, 0, classifier, PUBLISHED_LABELS)
            b = session_samples(s, 0, classifier, EXCHANGE_LABELS)
            assert np.array_equal(a.row, b.row) and np.array_equal(a.label, b.label)
    with pytest.raises(ValueError, match="unknown label rule 'tuck'"):
        session_samples(sessions[0], 0, "transfer_complete", "tuck")


def test_presets_and_policy_data_carry_the_rule():
    assert labels_for_preset("paper") == PUBLISHED_LABELS
    assert labels_for_preset("fast") == EXCHANGE_LABELS
    s = _transfer_session(85)
    published = PolicyData.from_sessions([s])
    exchange = PolicyData.from_sessions([s], EXCHANGE_LABELS)
    assert published.labels == PUBLISHED_LABELS and exchange.labels == EXCHANGE_LABELS
    go = {
        d.labels: d.samples["transfer_complete"].row[d.samples["transfer_complete"].label == GO]
        for d in (published, exchange)
    }
    assert go[EXCHANGE_LABELS].min() >= 85 > go[PUBLISHED_LABELS].min()
    with pytest.raises(ValueError, match="unknown label rule"):
        PolicyData.from_sessions([s], "tuck")


def test_label_report_puts_published_positives_before_the_exchange_and_exchange_ones_after(tmp_path):
    from policy.fact_csv import write_fact_csv
    from policy.label_report import label_figures, main

    write_fact_csv(_transfer_session(85), tmp_path / "p1.csv")  # no truth sidecar: the detected exchange
    rows, source = label_figures([tmp_path])
    by_rule = {r["rule"]: r for r in rows}
    assert source == "detected"
    assert (
        by_rule[PUBLISHED_LABELS]["positives"] == 50
        and by_rule[PUBLISHED_LABELS]["before_exchange_pct"] == 50.0
    )
    assert by_rule[PUBLISHED_LABELS]["waiting_go_pct"] > 0
    assert (
        by_rule[EXCHANGE_LABELS]["before_exchange_pct"] == 0.0
        and by_rule[EXCHANGE_LABELS]["waiting_go_pct"] == 0.0
    )
    assert main([str(tmp_path / "missing")]) == 2  # one line on stderr, no traceback


@pytest.mark.slow
def test_train_and_cv_honour_the_label_rule(tmp_path, capsys):
    from policy.bundle import load_bundle
    from policy.fact_csv import write_fact_csv
    from server.cli import main

    data = tmp_path / "fact"
    data.mkdir()
    for session in make_sessions(5, episodes=3):
        write_fact_csv(session, data / f"{session.name}.csv")
    common = ["--quiet", "--threads", "1", "--features", "body-v1"]
    for rule, extra in ((EXCHANGE_LABELS, []), (PUBLISHED_LABELS, ["--labels", "published"])):
        out = tmp_path / f"model_{rule}"
        assert main(["train", str(data), "--out", str(out), *common, *extra]) == 0
        assert load_bundle(out).manifest.training_data["labels"] == rule  # fast preset: exchange by default
        report = tmp_path / f"cv_{rule}.json"
        args = ["cv", str(data), "--by", "participant", "--classifier", "transfer_complete", "--fold", "1"]
        assert main([*args, *common, *extra, "--json", str(report)]) == 0
        assert json.loads(report.read_text())["labels"] == rule
    capsys.readouterr()

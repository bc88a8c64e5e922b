"""Shadow replay of a small recorded session through a model whose answers the test controls.

The "model" is an oracle (a unit-test fake of the bundle's numpy models):
it says "go" when the cue feature (nose x) is up in the newest frame and
reads the OTP from nose y. The recorded session raises the cue at chosen
times around each operator action, so the expected agreement, timing errors
and OTP confusion are known exactly.
"""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from policy.decision_log import DecisionLog, LoggedDecision
from policy.fact_schema import Otp
from policy.labels import key_times
from policy.shadow import decision_points_of, shadow_evaluate, shadow_markdown
from tests.policy.fake_sessions import make_session

CUE, OTP_FEATURE = 0, 1  # nose x, nose y
OTP_CODE = {Otp.LEFT: -1.0, Otp.MIDDLE: 0.0, Otp.RIGHT: 1.0}
OTPS = [Otp.MIDDLE, Otp.LEFT, Otp.MIDDLE, Otp.LEFT]


class _Oracle:
    def __init__(self, classes: int):
        self.classes = classes

    def probabilities(self, x: np.ndarray) -> np.ndarray:
        last = x[:, -1]
        if self.classes == 2:
            go = last[:, CUE] > 0.5
            return np.where(go[:, None], [0.9, 0.1], [0.1, 0.9])
        out = np.full((len(x), 3), 0.05)
        out[np.arange(len(x)), np.clip(np.round(last[:, OTP_FEATURE]).astype(int) + 1, 0, 2)] = 0.9
        return out


def _bundle() -> SimpleNamespace:
    names = ("episode_start", "transfer_start", "transfer_complete", "otp")
    classes = {n: ["go", "wait"] for n in names[:3]} | {"otp": ["LEFT", "MIDDLE", "RIGHT"]}
    thresholds = {n: (0.6, 0.4) for n in names[:3]} | {"otp": (0.4, 0.5, 0.1)}
    manifest = SimpleNamespace(
        vote_window_s=0.5, classifiers={n: SimpleNamespace(classes=classes[n]) for n in names}
    )
    return SimpleNamespace(
        version="oracle-1",
        manifest=manifest,
        classifiers=names,
        thresholds=lambda n: thresholds[n],
        feature_rule="raw-v1",
        context_rule=None,
        numpy_models={n: _Oracle(len(classes[n])) for n in names},
    )


def _recorded() -> DecisionLog:
    s = make_session("p3_recorded", len(OTPS), seed=4, otps=OTPS, cues=False)
    pose = s.pose
    keys = key_times(s)
    # Episode starts: cue 1.0 s before (agree), 4.0 s before (early), from 1.0 s after (late), never (missed).
    for k, span in zip(keys.episode_start, [(-10, 0), (-40, 0), (10, 30), None]):
        if span:
            pose[k + span[0] : k + span[1], CUE] = 1.0
    for k in np.concatenate([keys.transfer_start, keys.transfer_complete]):
        pose[k - 5 : k, CUE] = 1.0  # 0.5 s before: agree
    shown = [o for otp in OTPS for o in (otp, otp)]
    shown[3] = Otp.MIDDLE  # episode 1's transfer: the model would pick MIDDLE where the operator chose LEFT
    starts = np.sort(np.concatenate([keys.episode_start, keys.transfer_start]))
    for k, otp in zip(starts, shown):
        pose[k - 50 : k, OTP_FEATURE] = OTP_CODE[otp]
    reject_t = float(
        s.time[keys.episode_start[1] - 20]
    )  # the operator turned down a proposal during the early cue
    decisions = [
        LoggedDecision(
            time_s=reject_t + 0.5,
            proposal_time_s=reject_t,
            action="reject",
            decision_point="START_EPISODE",
            proposal_id="x",
        )
    ]
    return DecisionLog(s, decisions, participant="p3")


def test_decision_points_follow_the_robot_waits():
    s = _recorded().session
    points = decision_points_of(s)
    k = key_times(s)
    assert points[k.episode_start[0] - 1] == "START_EPISODE"
    assert points[k.transfer_start[0] - 1] == "START_TRANSFER"
    assert points[k.transfer_complete[0] - 1] == "TRANSFER_COMPLETE"
    assert points[k.episode_start[0] + 5] == ""  # driving: nothing to decide


def test_shadow_agreement_timing_errors_and_otp_confusion():
    report = shadow_evaluate(_bundle(), [_recorded()], tolerance_s=1.0)
    start = report.points["START_EPISODE"]
    assert (start.decisions, start.agree, start.early, start.late, start.missed) == (4, 1, 1, 1, 1)
    # first "go" = third cue frame (majority of a 5-frame vote)
    assert sorted(start.errors_s) == pytest.approx([-3.8, -0.8, 1.2])
    for name in ("START_TRANSFER", "TRANSFER_COMPLETE"):
        p = report.points[name]
        assert (p.decisions, p.agree) == (4, 4)
        assert p.errors_s == pytest.approx([-0.3] * 4)
    assert (start.rejected_replayed, start.rejected_repeated) == (1, 1)
    confusion = report.otp_confusion  # rows operator, columns policy: LEFT, MIDDLE, RIGHT
    assert confusion.tolist() == [[3, 1, 0], [0, 4, 0], [0, 0, 0]]
    assert report.otp_agreement == pytest.approx(7 / 8)
    assert report.timing_agreement == pytest.approx(9 / 12)
    text = shadow_markdown(report)
    assert "| START_EPISODE | 4 | 25.0 | 25.0 | 25.0 | 25.0 | -0.80 [" in text
    assert report.as_dict()["decision_points"]["START_TRANSFER"]["agree_pct"] == 100.0


def test_bad_tolerance_is_refused():
    with pytest.raises(ValueError, match="tolerance"):
        shadow_evaluate(_bundle(), [_recorded()], tolerance_s=0)

"""The per-bundle recommended proposal floor (policy/proposal_floor.py): onset counting, the rule, the record."""

from __future__ import annotations

import json

import numpy as np
import pytest

from policy import proposal_floor as pf
from policy.bundle import BundleError, default_bundle_path, load_bundle
from policy.vocabulary import DecisionPoint
from tests.policy.fake_sessions import make_session


def _trace(probability, go, positive, interval=None) -> pf.PointTrace:
    n = len(probability)
    return pf.PointTrace(
        probability=np.array(probability, float),
        go=np.array(go, bool),
        positive=np.array(positive, bool),
        interval=np.zeros(n, np.int64) if interval is None else np.array(interval, np.int64),
        row=np.arange(n, dtype=np.int64),
    )


def test_onsets_are_counted_where_a_confident_go_starts_and_judged_by_the_label_window():
    # an early "go" at 0.8 (spurious), a gap, then "go" at 0.99 in the label window (real)
    t = _trace([0.8, 0.8, 0.2, 0.99, 0.99], [1, 1, 0, 1, 1], [0, 0, 0, 1, 1])
    at0 = pf.counts_at(t, 0.0)
    assert (at0.onsets, at0.spurious, at0.decisions, at0.detected) == (2, 1, 1, 1)
    at9 = pf.counts_at(t, 0.9)  # the early go is under the floor: one real onset left
    assert (at9.onsets, at9.spurious, at9.detected) == (1, 0, 1)
    assert pf.counts_at(t, 0.995).detected_share == 0.0


def test_a_new_waiting_interval_starts_a_new_onset():
    t = _trace([0.9, 0.9], [1, 1], [1, 1], interval=[0, 1])
    assert pf.counts_at(t, 0.0).onsets == 2 and pf.counts_at(t, 0.0).decisions == 2


def _counts(floor, spurious, detected):
    return pf.FloorCounts(floor, onsets=100, spurious=spurious, decisions=100, detected=detected)


def test_the_rule_takes_the_lowest_floor_meeting_both_bounds():
    counts = [_counts(0.0, 50, 100), _counts(0.5, 10, 99), _counts(0.9, 5, 96), _counts(0.95, 0, 80)]
    assert pf.choose_floor(counts).floor == 0.5  # 10 % spurious is within MAX_SPURIOUS_SHARE


def test_detection_bounds_the_floor_when_spurious_onsets_stay_high():
    counts = [_counts(0.0, 60, 100), _counts(0.5, 40, 97), _counts(0.9, 20, 90)]
    assert pf.choose_floor(counts).floor == 0.5  # the highest floor that still detects 95 %
    assert pf.choose_floor([_counts(0.0, 60, 90), _counts(0.5, 40, 80)]).floor == 0.0


def test_recommended_floor_streams_the_sessions_and_records_the_rule():
    bundle = load_bundle(default_bundle_path())
    floor = pf.recommended_floor(bundle, [make_session("p1", 2, seed=1)], labels="published")
    assert floor["rule"] == pf.FLOOR_RULE and floor["sessions"] == ["p1"]
    assert floor["max_spurious_share"] == pf.MAX_SPURIOUS_SHARE
    assert set(floor["classifiers"]) == {"episode_start", "transfer_start", "transfer_complete"}
    for entry in floor["classifiers"].values():
        assert entry["floor"] in pf.GRID and entry["decisions"] == 2
        assert 0.0 <= entry["spurious_share"] <= 1.0 and 0.0 <= entry["detected_share"] <= 1.0


def test_a_bundle_with_a_floor_is_a_new_version_with_the_same_weights(tmp_path):
    bundle = load_bundle(default_bundle_path())
    floor = {"rule": pf.FLOOR_RULE, "classifiers": {"episode_start": {"floor": 0.96}}}
    new = pf.with_proposal_floor(bundle, floor, tmp_path / "b")
    assert new.version != bundle.version and new.manifest.parent_version == bundle.version
    assert new.manifest.weights_digest == bundle.manifest.weights_digest
    assert new.manifest.proposal_floor == floor
    assert pf.floor_at(new.manifest.proposal_floor, DecisionPoint.START_EPISODE) == 0.96
    assert pf.floor_at(new.manifest.proposal_floor, DecisionPoint.START_TRANSFER) == 0.0
    assert pf.floor_at(None, DecisionPoint.START_EPISODE) == 0.0
    manifest = json.loads((tmp_path / "b" / "manifest.json").read_text())
    manifest["proposal_floor"]["classifiers"]["episode_start"]["floor"] = 0.5  # edited by hand
    (tmp_path / "b" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(BundleError, match="does not match version id"):
        load_bundle(tmp_path / "b")
    with pytest.raises(BundleError, match="already exists"):
        pf.with_proposal_floor(bundle, floor, tmp_path / "b")


def test_a_personalised_bundle_keeps_the_floors_of_the_classifiers_it_did_not_adapt():
    bundle = load_bundle(default_bundle_path())
    recorded = bundle.manifest.proposal_floor["classifiers"]
    kept = pf.inherited_floor(bundle, ["otp"])  # personalisation adapts the OTP classifier only
    assert kept["classifiers"] == recorded and kept["inherited_from"] == bundle.version
    without = pf.inherited_floor(bundle, ["episode_start"])
    assert "episode_start" not in without["classifiers"] and "transfer_start" in without["classifiers"]
    assert pf.inherited_floor(bundle, list(recorded)) is None


@pytest.mark.slow
def test_retraining_from_decision_logs_records_the_floor_on_its_sessions(tmp_path):
    from policy.decision_log import logs_from_sessions
    from policy.retrain import retrain_bundle
    from policy.train import TrainPreset

    tiny = TrainPreset("tiny", learning_rate=3e-3, batch_size=256, max_epochs=1, patience=1)
    logs = logs_from_sessions([make_session(f"p{i}_x", 3, seed=i) for i in range(2)])
    parent = load_bundle(default_bundle_path())
    bundle = retrain_bundle(logs, tmp_path / "r", tiny, parent=parent, progress=False)
    floor = bundle.manifest.proposal_floor
    assert floor["rule"] == pf.FLOOR_RULE and floor["sessions"] == [log.session.name for log in logs]
    assert set(floor["classifiers"]) == {"episode_start", "transfer_start", "transfer_complete"}
    assert bundle.manifest.parent_version == parent.version  # the scratch copy is not the parent
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r"]  # and it is gone

"""PolicyRunner / BatchedPolicy: the published decision rule on crafted probabilities, frame checks."""

from __future__ import annotations

import numpy as np
import pytest

from policy.bundle import save_bundle
from policy.keypoints import KEYPOINT_INDEX
from policy.labels import CLASSIFIERS, classes_of
from policy.model import HandoverCNN
from policy.runner import BatchedPolicy, FrameRejected, PolicyRunner, first_over_threshold


class ScriptedModel:
    """Returns the next crafted probability row on every call (one row per window)."""

    def __init__(self, rows):
        self.rows = [np.asarray(r, np.float32) for r in rows]
        self.windows: list[np.ndarray] = []

    def probabilities(self, x):
        self.windows.extend(x)
        return np.stack([self.rows.pop(0) for _ in range(len(x))])


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    classifiers = {
        name: (HandoverCNN(len(classes_of(name))).weights(), np.zeros(100), np.ones(100))
        for name in CLASSIFIERS
    }
    return save_bundle(
        tmp_path_factory.mktemp("b") / "bundle",
        classifiers,
        preset={"name": "test"},
        seed=0,
        training_data={"fingerprint": "x", "sessions": []},
    )


def _frame(value: float = 0.1) -> np.ndarray:
    f = np.full((25, 4), value)
    f[:, 3] = 0.9
    return f


def _runner(bundle, scripts: dict[str, list]) -> PolicyRunner:
    runner = PolicyRunner(bundle, "fetch1")
    runner.bundle = type(bundle).__new__(type(bundle))  # a shallow copy whose models we can replace
    runner.bundle.__dict__.update(bundle.__dict__)
    runner.bundle.numpy_models = {**bundle.numpy_models, **{k: ScriptedModel(v) for k, v in scripts.items()}}
    return runner


@pytest.mark.parametrize(
    ("probs", "thresholds", "expected"),
    [
        ([0.61, 0.39], (0.6, 0.4), 0),
        ([0.59, 0.41], (0.6, 0.4), 1),
        ([0.45, 0.35, 0.2], (0.4, 0.5, 0.1), 0),
        ([0.35, 0.55, 0.1], (0.4, 0.5, 0.1), 1),
        ([0.35, 0.45, 0.2], (0.4, 0.5, 0.1), 2),  # RIGHT wins with only 0.2
        ([0.4, 0.5, 0.1], (0.4, 0.5, 0.1), 1),  # nothing exceeds: most probable
    ],
)
def test_first_class_over_its_threshold(probs, thresholds, expected):
    assert first_over_threshold(np.array(probs), thresholds) == expected


def test_no_prediction_until_the_window_holds_five_steps(bundle):
    runner = _runner(bundle, {"transfer_complete": [[0.9, 0.1]] * 5})
    steps = [runner.push(_frame(), 0.1 * i, "TRANSFER_COMPLETE") for i in range(5)]
    assert [s.ready for s in steps] == [False] * 4 + [True]
    assert "window filling (4/5 steps)" in steps[3].note
    assert steps[4].go and steps[4].model_version == bundle.version


def test_decisions_follow_the_threshold_rule_and_a_half_second_majority_vote(bundle):
    go, wait = [0.9, 0.1], [0.2, 0.8]
    script = [go, go, go, wait, wait, wait, go]
    runner = _runner(bundle, {"transfer_complete": script})
    for i in range(4):
        runner.push(_frame(), 0.1 * i, "TRANSFER_COMPLETE")
    out = [runner.push(_frame(), 0.4 + 0.1 * i, "TRANSFER_COMPLETE").timing for i in range(len(script))]
    assert [o.step_class for o in out] == ["go", "go", "go", "wait", "wait", "wait", "go"]
    # 5 steps = 0.5 s vote: go until waits outnumber goes among the last 5
    assert [o.decision for o in out] == ["go", "go", "go", "go", "go", "wait", "wait"]
    assert [o.votes for o in out] == [1, 2, 3, 4, 5, 5, 5]
    assert out[0].thresholds == (0.6, 0.4) and out[0].probabilities == pytest.approx(go)


def test_start_episode_reports_timing_and_otp(bundle):
    runner = _runner(bundle, {"episode_start": [[0.7, 0.3]] * 5, "otp": [[0.3, 0.3, 0.4]] * 5})
    for i in range(5):
        step = runner.push(_frame(), 0.1 * i, "START_EPISODE")
    assert set(step.outputs) == {"episode_start", "otp"}
    assert step.go and step.otp == "RIGHT"  # LEFT 0.3 <= 0.4, MIDDLE 0.3 <= 0.5, RIGHT 0.4 > 0.1


def test_thresholds_and_vote_window_change_at_run_time_and_are_recorded(bundle):
    runner = _runner(bundle, {"transfer_complete": [[0.55, 0.45]] * 12})
    for i in range(5):
        step = runner.push(_frame(), 0.1 * i, "TRANSFER_COMPLETE")
    assert step.timing.decision == "wait"
    runner.set_thresholds("transfer_complete", [0.5, 0.5])
    runner.set_vote_window(0.2)
    step = runner.push(_frame(), 0.5, "TRANSFER_COMPLETE")
    assert step.timing.thresholds == (0.5, 0.5) and step.vote_window_s == 0.2
    assert step.timing.step_class == "go" and step.timing.votes == 2  # 0.4 s and 0.5 s
    assert step.timing.decision == "go"  # tie goes to the most recent
    with pytest.raises(ValueError, match="needs 3 thresholds"):
        runner.set_thresholds("otp", [0.5, 0.5])
    with pytest.raises(ValueError, match="vote window"):
        runner.set_vote_window(0)


def test_a_new_decision_point_starts_a_new_vote(bundle):
    runner = _runner(
        bundle, {"episode_start": [[0.9, 0.1]] * 5, "transfer_start": [[0.1, 0.9]], "otp": [[0, 1, 0]] * 6}
    )
    for i in range(5):
        runner.push(_frame(), 0.1 * i, "START_EPISODE")
    step = runner.push(_frame(), 0.5, "START_TRANSFER")
    assert step.timing.classifier == "transfer_start" and step.timing.votes == 1 and not step.go
    assert runner.push(_frame(), 0.6, None).outputs == {}


def test_missing_keypoints_hold_their_last_seen_position_with_confidence_zero(bundle):
    runner = _runner(bundle, {"transfer_complete": [[0.5, 0.5]] * 5})
    nose = KEYPOINT_INDEX["nose"]
    for i in range(4):
        runner.push(_frame(0.1 * (i + 1)), 0.1 * i, "TRANSFER_COMPLETE")
    lost = _frame(0.5)
    lost[nose] = [np.nan, np.nan, np.nan, 0.0]
    step = runner.push(lost, 0.4, "TRANSFER_COMPLETE")
    assert step.missing_keypoints == 1
    window = runner.bundle.numpy_models["transfer_complete"].windows[-1]
    assert window[-1, 4 * nose : 4 * nose + 4].tolist() == pytest.approx([0.4, 0.4, 0.4, 0.0])
    assert np.isfinite(window).all()


def test_a_keypoint_never_seen_is_zero(bundle):
    runner = _runner(bundle, {"transfer_complete": [[0.5, 0.5]]})
    frame = _frame()
    frame[:, 3] = np.nan  # unknown confidence counts as not seen
    for i in range(5):
        step = runner.push(frame, 0.1 * i, "TRANSFER_COMPLETE")
    assert step.missing_keypoints == 25
    assert not runner.bundle.numpy_models["transfer_complete"].windows[-1].any()


@pytest.mark.parametrize(
    ("frame", "reason"),
    [
        (np.zeros((25, 3)), r"shape \(25, 3\)"),
        (np.zeros(99), r"shape \(99,\)"),
        ("nose", "not a numeric array"),
    ],
)
def test_malformed_frames_are_refused_with_a_reason(bundle, frame, reason):
    runner = PolicyRunner(bundle, "fetch2")
    with pytest.raises(FrameRejected, match=reason) as info:
        runner.push(frame, 0.0, "START_EPISODE")
    assert info.value.robot_id == "fetch2"


def test_nan_coordinates_on_a_seen_keypoint_are_refused_and_change_nothing(bundle):
    runner = PolicyRunner(bundle)
    frame = _frame()
    frame[KEYPOINT_INDEX["left_wrist"], 0] = np.nan
    with pytest.raises(FrameRejected, match="NaN or infinite coordinates with confidence > 0 for left_wrist"):
        runner.push(frame, 0.0, None)
    assert runner.push(_frame(), 0.0, None).window_steps == 1  # the refused frame was not counted
    bad_conf = _frame()
    bad_conf[0, 3] = 1.5
    with pytest.raises(FrameRejected, match="confidence outside"):
        runner.push(bad_conf, 0.1, None)
    with pytest.raises(FrameRejected, match="before the previous frame"):
        runner.push(_frame(), -1.0, None)


def test_a_gap_in_the_stream_restarts_the_window(bundle):
    runner = PolicyRunner(bundle)
    for i in range(5):
        runner.push(_frame(), 0.1 * i, "TRANSFER_COMPLETE")
    step = runner.push(_frame(), 2.0, "TRANSFER_COMPLETE")
    assert not step.ready and step.window_steps == 1 and "gap" in step.note


def test_flat_frames_and_enum_decision_points_are_accepted(bundle):
    from enum import Enum

    class Point(str, Enum):
        START_EPISODE = "START_EPISODE"

    runner = PolicyRunner(bundle)
    for i in range(5):
        step = runner.push(_frame().reshape(-1), 0.1 * i, Point.START_EPISODE)
    assert step.ready and step.decision_point == "START_EPISODE"
    with pytest.raises(ValueError, match="unknown decision point"):
        runner.push(_frame(), 0.6, "DANCE")


def test_batched_policy_equals_one_runner_per_robot(bundle):
    rng = np.random.default_rng(0)
    robots = [f"fetch{i}" for i in range(6)]
    points = [
        "START_EPISODE",
        "START_TRANSFER",
        "TRANSFER_COMPLETE",
        None,
        "START_EPISODE",
        "TRANSFER_COMPLETE",
    ]
    batched = BatchedPolicy(bundle)
    single = {r: PolicyRunner(bundle, r) for r in robots}
    for t in range(8):
        frames = {r: (rng.uniform(-1, 1, (25, 4)).clip(0, 1), 0.1 * t, p) for r, p in zip(robots, points)}
        frames["fetch5"] = (np.zeros(7), 0.1 * t, "TRANSFER_COMPLETE")  # refused, others unaffected
        out = batched.step(frames)
        assert isinstance(out["fetch5"], FrameRejected)
        for r in robots[:5]:
            expected = single[r].push(*frames[r])
            assert out[r].outputs.keys() == expected.outputs.keys()
            for name, o in expected.outputs.items():
                assert out[r].outputs[name].probabilities == pytest.approx(o.probabilities, abs=1e-6)
                assert out[r].outputs[name].decision == o.decision

"""The serving fast paths of issue 14's context bundles give the reference's numbers bit for bit: a
`ContextBuilder` (policy.context_builder) equals `policy.temporal.context_vector` on random histories,
dropped and NaN keypoints, histories with no body and padded session starts, for every rule, in the
runner too; a `BodyWindow` (policy.body_window) equals `policy.features.apply_rule`, a `JointCNN`
(policy.joint_models) each CNN alone, and a runner's step the reference forward of its models; a forest's one-input walk (`NumpyForest._leaf_of_one`) reaches the leaves of the level
walk the batched path uses."""

from __future__ import annotations

import numpy as np
import pytest

from policy.body_window import BodyWindow
from policy.bundle import default_bundle_path, load_bundle
from policy.comparison import Boosting
from policy.context_builder import ContextBuilder
from policy.ensemble import cnn_of
from policy.features import BODY_V1, RAW_V1, apply_rule
from policy.joint_models import JointCNN
from policy.keypoints import KEYPOINT_INDEX
from policy.runner import PolicyRunner
from policy.temporal import CONTEXT_RULES, context_rule, context_vector, pad_history
from tests.policy.test_features import simulated_session_with_drops
from tests.policy.test_temporal import _bundle

LS, RS = KEYPOINT_INDEX["left_shoulder"], KEYPOINT_INDEX["right_shoulder"]
RULES = sorted(CONTEXT_RULES)
CUE_5S = pytest.param("summary-cue-5s-v1", marks=pytest.mark.slow)  # its test bundle's trees take ~2.5 s


@pytest.fixture(scope="module")
def session():
    return simulated_session_with_drops()


def _same_bits(got: np.ndarray, expected: np.ndarray) -> None:
    """Equal to the last bit (NaN payloads and the sign of zero included), float32 both."""
    assert got.dtype == expected.dtype == np.float32 and got.shape == expected.shape
    np.testing.assert_array_equal(got.view(np.uint32), expected.view(np.uint32))


def _histories(rng: np.random.Generator, steps: int, n: int) -> list[np.ndarray]:
    """Random bodies of random size and place with keypoints dropped (zeros, or the last seen values
    as a runner keeps them), some with NaN coordinates where unseen, some with no body at all."""
    out = []
    for i in range(n):
        k = np.zeros((steps, 25, 4))
        k[..., :3] = rng.uniform(-1, 1, 3) + rng.uniform(0.05, 2) * rng.normal(size=(steps, 25, 3))
        k[..., :3] += np.cumsum(rng.normal(0, 0.02, (steps, 25, 3)), axis=0)  # motion
        k[..., 3] = rng.uniform(0.01, 1, (steps, 25))
        unseen = rng.random((steps, 25)) < rng.choice([0.0, 0.05, 0.3])
        k[..., 3][unseen] = 0.0
        kind = i % 6
        if kind == 1:
            k[..., :3][unseen] = 0.0  # as synth writes a dropped keypoint
        elif kind == 2:
            k[..., :3][unseen] = np.nan  # unseen and unknown
        elif kind == 3:
            k[:, [LS, RS], 3] = 0.0  # no frame shows both shoulders: no body
        elif kind == 4:
            k[:, RS, :2] = k[:, LS, :2] + 1e-8  # shoulders on top of each other: no body either
        elif kind == 5:
            k = pad_history(k[: rng.integers(1, steps)].reshape(-1, 100), steps)  # a session start
        out.append(np.ascontiguousarray(k.reshape(steps, 100), np.float32))
    return out


@pytest.mark.parametrize("rule", RULES)
def test_the_builder_gives_the_reference_context_vector_bit_for_bit(rule):
    steps = context_rule(rule).steps
    builder = ContextBuilder(rule)
    histories = _histories(np.random.default_rng(steps + len(rule)), steps, 120)
    reference = context_vector(np.stack(histories), BODY_V1, rule)  # as training calls it: all at once
    for history, expected in zip(histories, reference):
        _same_bits(builder.vector(history), expected)
        _same_bits(builder.vector(history), context_vector(history, BODY_V1, rule))  # one at a time
    assert np.isnan(np.stack(histories)).any()  # NaN where unseen (the reference then finds no body)


@pytest.mark.parametrize("steps", [5, 50])
def test_the_body_window_gives_the_feature_rules_window_bit_for_bit(steps):
    """policy.body_window (the runner's body-v1 window) against policy.features.apply_rule."""
    body = BodyWindow(steps)
    windows = _histories(np.random.default_rng(steps), steps, 120)
    reference = apply_rule(np.stack(windows), BODY_V1)
    for window, expected in zip(windows, reference):
        got = body.window(window)
        _same_bits(got, expected)
        _same_bits(got, apply_rule(window, BODY_V1))
        got[:] = 0  # a new array each call
        coords, seen = body.coords(window)
        np.testing.assert_array_equal(coords, expected.reshape(steps, 25, 4)[..., :3].astype(np.float64))
        np.testing.assert_array_equal(seen, expected.reshape(steps, 25, 4)[..., 3] > 0)


def test_the_builder_returns_a_new_vector_each_step():
    builder = ContextBuilder("summary-3s-v1")
    a, b = _histories(np.random.default_rng(0), 30, 2)
    first = builder.vector(a)
    kept = first.copy()
    builder.vector(b)
    _same_bits(first, kept)


def test_the_builder_refuses_what_it_cannot_serve_in_one_line():
    with pytest.raises(ValueError, match="is served under body-v1 only, not 'raw-v1'"):
        ContextBuilder("summary-3s-v1", RAW_V1)
    with pytest.raises(
        ValueError, match=r"needs a float32 history of shape \(30, 100\), got float64 \(30, 100\)"
    ):
        ContextBuilder("summary-3s-v1").vector(np.zeros((30, 100)))
    with pytest.raises(ValueError, match=r"got float32 \(50, 100\)"):
        ContextBuilder("summary-3s-v1").vector(np.zeros((50, 100), np.float32))
    with pytest.raises(ValueError, match="unknown context rule 'summary'"):
        ContextBuilder("summary")


@pytest.mark.parametrize("rule", ["summary-3s-v1", CUE_5S])
def test_the_runner_serves_the_reference_vector_of_its_history(tmp_path, rule):
    """Frames with NaN coordinates on unseen keypoints, NaN confidences, dropped shoulders, a gap
    (the history restarts as a session start) and a hot swap: each step's context is the reference
    vector of the frames the runner kept."""
    rng = np.random.default_rng(7)
    runner = PolicyRunner(_bundle(tmp_path / "b", rule), "fetch1")
    steps, compared, t = context_rule(rule).steps, 0, 0.0
    for i in range(160):
        frame = rng.uniform(-1, 1, (25, 4))
        frame[:, 3] = rng.uniform(0, 1, 25)
        unseen = rng.random(25) < 0.2
        frame[unseen, :3] = np.nan
        frame[unseen, 3] = rng.choice([0.0, np.nan], unseen.sum())
        if i % 37 < 3:
            frame[[LS, RS], 3] = 0.0
        t += 1.0 if i == 90 else 0.1  # a gap: window and history restart
        if i == 120:
            runner.set_bundle(runner.bundle)  # a hot swap: the builder made again
        pending = runner.prepare(frame, t, "START_EPISODE")
        if pending.context is not None:
            expected = context_vector(runner._history.history(steps), BODY_V1, rule)
            _same_bits(pending.context, expected)
            compared += 1
    assert compared > 140


@pytest.mark.parametrize("num_classes", [2, 3])
def test_one_inputs_walk_reaches_the_leaves_of_the_level_walk(num_classes):
    rng = np.random.default_rng(num_classes)
    x = rng.normal(size=(300, 5, 100))
    y = np.digitize(x[:, -1, 0] + 0.5 * x[:, 2, 7], [-0.4, 0.6][: num_classes - 1])
    forest = Boosting.fit(x, y, seed=0, max_iter=8).forest(num_classes)
    assert forest.depth > 2
    test = rng.normal(size=(60, 575))
    test[::7, rng.integers(0, 575, 10)] = np.nan  # NaN goes right, as in scikit-learn
    test[1::9] = forest.threshold[forest.threshold < np.inf][0]  # exactly on a threshold
    batched = forest.probabilities(test)
    for row, expected in zip(test, batched):
        np.testing.assert_array_equal(forest._leaf_of_one(row), forest._leaves(row[None]))
        got = forest.probabilities(row[None])[0]
        np.testing.assert_array_equal(got.view(np.uint64), expected.view(np.uint64))


def test_the_joint_cnn_gives_each_cnns_probabilities_bit_for_bit():
    bundle = load_bundle(default_bundle_path())
    rng = np.random.default_rng(3)
    for names in (("episode_start", "otp"), ("transfer_start", "otp"), tuple(bundle.classifiers)):
        cnns = [cnn_of(bundle.numpy_models[n]) for n in names]
        joint = JointCNN(cnns)
        for batch in (1, 1, 3):
            x = (rng.normal(size=(batch, 5, 100)) * rng.uniform(0.1, 3)).astype(np.float32)
            for cnn, got in zip(cnns, joint.probabilities(x)):
                _same_bits(got, cnn.probabilities(x))


@pytest.mark.parametrize("context", [None, "summary-3s-v1", CUE_5S])
def test_a_runners_step_is_the_reference_computation_bit_for_bit(tmp_path, session, context):
    """Every output of `PolicyRunner.push` (the fast paths: body window, context builder, joint CNN,
    one-input tree walk) against the models' reference forward on `apply_rule` windows and
    `context_vector` histories, on a simulated session with dropped keypoints: the default bundle, and
    a context bundle."""
    bundle = load_bundle(default_bundle_path()) if context is None else _bundle(tmp_path / "b", context)
    runner = PolicyRunner(bundle, "fetch1")
    points = ["START_EPISODE", "START_TRANSFER", "TRANSFER_COMPLETE", None]
    checked = 0
    for row, frame in enumerate(session.pose[:400]):
        point = points[(row // 40) % 4]
        step = runner.push(frame, 0.1 * row, point)
        if not step.ready:
            continue
        window = apply_rule(runner._window, BODY_V1)[None]
        vector = None
        if context:
            vector = context_vector(runner._history.history(context_rule(context).steps), BODY_V1, context)[
                None
            ]
        for name, out in step.outputs.items():
            model = bundle.numpy_models[name]
            expected = model.probabilities(window, vector) if context else model.probabilities(window)
            assert out.probabilities == tuple(expected[0].tolist()), (row, name)
            checked += 1
    assert checked > 400

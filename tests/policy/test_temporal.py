"""Temporal context served (policy.temporal): one function builds the context vector in training and in
the runner, the bundle records its context rule, the ensemble's members read it, bad recipes and bundles
are refused by name."""

from __future__ import annotations

import functools
import json

import numpy as np
import pytest

from policy.bundle import BundleError, load_bundle, save_bundle
from policy.comparison import Boosting
from policy.dataset import PolicyData
from policy.ensemble import NumpyEnsemble, NumpyForest, NumpyLogistic, member_arrays
from policy.features import BODY_V1, RAW_V1, FeatureRecipe
from policy.keypoints import KEYPOINT_INDEX
from policy.labels import CLASSIFIERS, classes_of
from policy.model import HandoverCNN
from policy.runner import PolicyRunner
from policy.temporal import (
    CONTEXT_RULES,
    CUE_FEATURES,
    SUMMARY_FEATURES,
    FrameHistory,
    context_arrays,
    context_rule,
    context_vector,
    history_windows,
)
from server.cli import main
from tests.policy.test_features import simulated_session_with_drops

LS, RS = KEYPOINT_INDEX["left_shoulder"], KEYPOINT_INDEX["right_shoulder"]
RULE = "summary-cue-3s-v1"


@pytest.fixture(scope="module")
def session():
    return simulated_session_with_drops()


def _recipe(context: str = RULE) -> FeatureRecipe:
    return FeatureRecipe(BODY_V1, augment=False, otp_oversampling="none", model="ensemble", context=context)


@functools.cache
def _forest(num_classes: int, width: int) -> NumpyForest:
    """A few trees fitted on random windows and `width` context values (splits on both)."""
    rng = np.random.default_rng(width)
    x, c = rng.normal(size=(120, 5, 100)), rng.normal(size=(120, width)) if width else None
    return Boosting.fit(x, rng.integers(0, num_classes, 120), seed=0, max_iter=3, extra=c).forest(num_classes)


def _members(context: str | None) -> tuple[dict, dict]:
    """Untrained CNNs and members reading `context`'s vector (none: the window only): a random
    logistic layer and a few fitted trees (the weights do not matter here, the inputs do)."""
    width = 500 + (context_rule(context).width if context else 0)
    rng = np.random.default_rng(0)
    cnn, members = {}, {}
    for name in CLASSIFIERS:
        n = len(classes_of(name))
        cnn[name] = (HandoverCNN(n).weights(), np.zeros(100), np.ones(100))
        logistic = NumpyLogistic(
            np.zeros(width), np.ones(width), rng.normal(0, 0.05, (width, n)), np.zeros(n)
        )
        members[name] = member_arrays(logistic, _forest(n, width - 500))
    return cnn, members


def _bundle(path, context: str | None = RULE):
    cnn, members = _members(context)
    recipe = _recipe(context) if context else _recipe(None)
    return save_bundle(path, cnn, preset={}, seed=0, training_data={}, recipe=recipe, members=members)


@pytest.mark.parametrize(
    "rule", [r if r == RULE else pytest.param(r, marks=pytest.mark.slow) for r in sorted(CONTEXT_RULES)]
)
def test_training_and_serving_give_the_same_context_vector(tmp_path, session, rule):
    """Every row from the first full window on (so the start of the session, with fewer frames than the
    history), with dropped keypoints: the runner's context equals the training rows' (same function,
    bit for bit), and the windows too."""
    bundle = _bundle(tmp_path / "b", rule)
    assert load_bundle(tmp_path / "b").context_rule == rule
    pose = np.ascontiguousarray(session.pose, np.float32)  # as PolicyData keeps it
    steps = context_rule(rule).steps
    rows = np.arange(4, len(pose))
    history = history_windows([pose], np.zeros(len(rows), np.int32), rows, steps)
    trained = context_vector(history, BODY_V1, rule)
    assert trained.shape == (len(rows), context_rule(rule).width)
    runner = PolicyRunner(bundle, "fetch1")
    served = {}
    for row, frame in enumerate(session.pose):
        pending = runner.prepare(frame, 0.1 * row, "START_EPISODE")
        if pending.context is not None:
            served[row] = pending.context
    assert sorted(served) == rows.tolist()
    np.testing.assert_array_equal(np.stack([served[int(r)] for r in rows]), trained)
    dropped = (history.reshape(len(rows), steps, 25, 4)[..., 3] == 0).any(axis=(1, 2))
    assert dropped.any(), "histories with dropped keypoints"
    assert rows[0] < steps  # the start of the session is compared too

    data = PolicyData.from_sessions([session])
    samples = data.samples["otp"]
    windows, contexts, labels = context_arrays(
        data.poses, "otp", samples, np.random.default_rng(0), False, _recipe(rule)
    )
    np.testing.assert_array_equal(contexts, trained[samples.row - 4])
    np.testing.assert_array_equal(labels, samples.label)


def test_a_gap_or_a_reset_restarts_the_history_as_a_session_start(tmp_path, session):
    bundle = _bundle(tmp_path / "b")
    frames = session.pose[:80]
    runner, fresh = PolicyRunner(bundle), PolicyRunner(bundle)
    for i, frame in enumerate(frames[:40]):
        runner.prepare(frame, 0.1 * i, "START_EPISODE")
    for i, frame in enumerate(frames[40:]):  # 1 s gap: the window and the history restart
        a = runner.prepare(frame, 5.0 + 0.1 * i, "START_EPISODE")
        b = fresh.prepare(frame, 0.1 * i, "START_EPISODE")
        assert (a.context is None) == (b.context is None)
        if a.context is not None:
            np.testing.assert_array_equal(a.context, b.context)
    runner.reset()
    with pytest.raises(ValueError, match="no frames kept"):
        runner._history.history(30)


def test_the_history_keeps_the_last_frames_and_pads_like_a_session_start():
    history = FrameHistory(4)
    frames = np.arange(6 * 100, dtype=np.float32).reshape(6, 100)
    history.push(frames[0])
    np.testing.assert_array_equal(history.history(3), frames[[0, 0, 0]])
    for f in frames[1:]:
        history.push(f)
    np.testing.assert_array_equal(history.history(3), frames[3:])
    np.testing.assert_array_equal(history.history(6), frames[[2, 2, 2, 3, 4, 5]])  # 4 kept, padded


def test_cue_features_measure_a_hand_raised_and_held():
    """The right wrist above its shoulder for the last 12 of 30 steps (held: 12/30), moving toward the
    camera; the left at the desk; no hand at the head."""
    k = np.zeros((30, 25, 4))
    k[..., 3] = 1.0
    k[:, LS, :2], k[:, RS, :2] = (0.2, 0.5), (0.4, 0.5)
    lw, rw, nose = KEYPOINT_INDEX["left_wrist"], KEYPOINT_INDEX["right_wrist"], KEYPOINT_INDEX["nose"]
    k[:, nose, :2] = (0.3, 0.3)
    k[:, lw, :2] = (0.2, 0.8)
    k[:, rw, :2] = (0.45, 0.8)
    k[18:, rw, 1] = 0.35  # raised above the shoulder (y grows downwards)
    k[18:, rw, 2] = -0.2  # toward the camera
    vector = context_vector(k.reshape(30, 100), BODY_V1, "summary-cue-3s-v1")
    cue = vector[SUMMARY_FEATURES:]
    assert cue.shape == (CUE_FEATURES,)
    left, right = cue[:7], cue[7:14]
    assert left[0] == 0 and left[1] == 0  # never up
    assert right[0] == pytest.approx(12 / 30) and right[1] == pytest.approx(12 / 30)
    assert right[2] > 0 and right[3] > 0  # above the shoulder now, held toward the camera
    assert cue[14] < 0  # not both hands up


def test_context_recipes_that_cannot_be_served_are_refused_by_name():
    with pytest.raises(ValueError, match="unknown context rule 'summary'; this code knows summary-3s-v1"):
        _recipe("summary")
    with pytest.raises(ValueError, match="needs the body-v1 feature rule, not 'raw-v1'"):
        FeatureRecipe(RAW_V1, otp_oversampling="none", model="ensemble", context=RULE)
    with pytest.raises(ValueError, match="needs OTP over-sampling 'none', not 'left'"):
        FeatureRecipe(BODY_V1, otp_oversampling="left", model="ensemble", context=RULE)
    with pytest.raises(ValueError, match="model 'cnn' has none"):
        FeatureRecipe(BODY_V1, otp_oversampling="none", model="cnn", context=RULE)


def test_bundles_record_their_context_rule_and_refuse_a_mismatch(tmp_path):
    plain = _bundle(tmp_path / "plain", None)
    assert plain.context_rule is None and "context" not in plain.manifest.recipe
    with_context = load_bundle(_bundle(tmp_path / "ctx").path)
    assert with_context.context_rule == RULE and with_context.recipe.context == RULE
    model = with_context.numpy_models["episode_start"]
    assert isinstance(model, NumpyEnsemble) and model.context_width == context_rule(RULE).width
    with pytest.raises(ValueError, match="reads a context of 342 values"):
        model.probabilities(np.zeros((1, 5, 100), np.float32))
    cnn, members = _members(None)  # members that read no context, in a bundle that says it has one
    with pytest.raises(BundleError, match="logistic member reads 500 inputs, expected 842"):
        save_bundle(
            tmp_path / "bad", cnn, preset={}, seed=0, training_data={}, recipe=_recipe(), members=members
        )
    manifest = json.loads((tmp_path / "ctx" / "manifest.json").read_text())
    manifest["context_rule"] = "summary-9s-v9"
    (tmp_path / "ctx" / "manifest.json").write_text(json.dumps(manifest))
    with pytest.raises(BundleError, match="unknown context rule 'summary-9s-v9'"):
        load_bundle(tmp_path / "ctx")


def test_train_refuses_context_with_the_raw_rule_in_one_line(tmp_path, session):
    from policy.fact_csv import write_fact_csv

    write_fact_csv(session, tmp_path / "p1.csv")
    args = ["train", str(tmp_path), "--out", str(tmp_path / "m"), "--quiet", "--context", RULE]
    with pytest.raises(SystemExit, match="train: error: temporal context .* needs the body-v1 feature rule"):
        main(args + ["--features", RAW_V1])


@pytest.mark.slow
def test_retraining_from_decision_logs_keeps_the_context_rule(tmp_path):
    """`train --from-db` / the console's retraining jobs from a context bundle: the new bundle has the
    parent's rule and members fitted on the context vectors (the same function as `train`)."""
    from policy.decision_log import logs_from_sessions
    from policy.retrain import build_labels, retrain_bundle, training_inputs
    from policy.train import TrainPreset
    from tests.policy.fake_sessions import Otp, make_session

    tiny = TrainPreset("tiny", learning_rate=3e-3, batch_size=256, max_epochs=1, patience=1)
    parent = _bundle(tmp_path / "parent")
    logs = logs_from_sessions(
        [make_session(f"p{i}_x", 3, seed=i, otps=[Otp.LEFT, Otp.MIDDLE] * 2) for i in range(2)]
    )
    bundle = load_bundle(retrain_bundle(logs, tmp_path / "new", tiny, parent=parent, progress=False).path)
    assert bundle.context_rule == RULE and bundle.manifest.parent_version == parent.version
    assert len(bundle.members["otp"]["logistic.mean"]) == 500 + context_rule(RULE).width
    labelled = build_labels(logs, "otp")
    x, context, y = training_inputs(logs, labelled, "otp", np.random.default_rng(1), _recipe())
    assert context.shape == (len(x), context_rule(RULE).width) and len(y) == len(x)
    bundle.numpy_models["otp"].probabilities(x, context)

"""The feature rule (policy.features): one rule for training and serving, what it is invariant to,
how it treats dropped keypoints, augmentation, OTP over-sampling modes and the bundle's record of it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from policy.bundle import BundleError, _version_id, default_bundle_path, load_bundle, save_bundle
from policy.dataset import PolicyData
from policy.features import (
    BODY_V1,
    LEGACY_RULE,
    RAW_V1,
    FeatureRecipe,
    apply_rule,
    augment_windows,
    check_oversampling,
)
from policy.keypoints import KEYPOINT_INDEX
from policy.labels import CLASSIFIERS, LEFT, MIDDLE, RIGHT, classes_of, mirror_windows, oversample_otp
from policy.model import HandoverCNN
from policy.runner import PolicyRunner
from robot_bridge.sim.synth import simulate_session

LS, RS = KEYPOINT_INDEX["left_shoulder"], KEYPOINT_INDEX["right_shoulder"]


def _bundle(path, recipe: FeatureRecipe):
    classifiers = {
        name: (HandoverCNN(len(classes_of(name))).weights(), np.zeros(100), np.ones(100))
        for name in CLASSIFIERS
    }
    return save_bundle(
        path, classifiers, preset={"name": "test"}, seed=0, training_data={"fingerprint": "x"}, recipe=recipe
    )


def _random_windows(n: int, seed: int = 0, dropout: float = 0.1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    w = rng.uniform(-0.8, 0.8, (n, 5, 25, 4))
    w[..., 3] = rng.uniform(0.3, 1.0, (n, 5, 25))
    dropped = rng.random((n, 5, 25)) < dropout
    w[dropped] = 0.0  # as synth writes a dropped keypoint
    return w.reshape(n, 5, 100)


def simulated_session_with_drops():
    """Two minutes of the real simulator (episodes, detector dropouts), with extra dropped keypoints
    written as synth writes them (zeros), so the OTP windows surely contain some."""
    s, _ = simulate_session(0, 2.0, seed=3)
    k = s.pose.reshape(len(s), 25, 4)
    dropped = np.random.default_rng(1).random((len(s), 25)) < 0.03
    dropped[:, [LS, RS]] = False
    k[dropped] = 0.0
    return s


@pytest.fixture(scope="module")
def session():
    return simulated_session_with_drops()


@pytest.mark.parametrize("rule", [BODY_V1, RAW_V1])
def test_training_and_serving_give_the_same_window(tmp_path, session, rule):
    recipe = FeatureRecipe(rule, augment=False, otp_oversampling="none")
    data = PolicyData.from_sessions([session])
    samples = data.samples["otp"]
    assert len(samples) > 20
    trained, _ = data.arrays("otp", samples, np.random.default_rng(0), training=False, recipe=recipe)

    runner = PolicyRunner(_bundle(tmp_path / "b", recipe), "fetch1")
    served = {}
    for row, frame in enumerate(session.pose):
        pending = runner.prepare(frame, 0.1 * row, "START_EPISODE")
        if pending.window is not None:
            served[row] = pending.window
    dropped_in_window = []
    for i, row in enumerate(samples.row):
        window_rows = session.pose[row - 4 : row + 1].reshape(5, 25, 4)
        dropped_in_window.append(bool((window_rows[..., 3] == 0).any()))
        if rule == BODY_V1 or not dropped_in_window[-1]:
            np.testing.assert_array_equal(served[int(row)], trained[i])
    assert any(dropped_in_window), "the session should contain dropped keypoints"
    if rule == RAW_V1:  # the skew body-v1 removes: the runner carries a dropped keypoint's last values
        differ = [not np.array_equal(served[int(r)], trained[i]) for i, r in enumerate(samples.row)]
        assert any(d for d, dropped in zip(differ, dropped_in_window) if dropped)


def test_body_rule_is_invariant_to_body_scale_and_image_translation():
    w = _random_windows(200, seed=1)
    rng = np.random.default_rng(2)
    scale = rng.uniform(0.4, 2.5, (200, 1, 1))
    shift = rng.uniform(-1.0, 1.0, (200, 1, 3))
    k = w.reshape(200, 5, 25, 4).copy()
    seen = k[..., 3:] > 0
    k[..., :3] = np.where(seen, scale[..., None] * k[..., :3] + shift[:, :, None, :], k[..., :3])
    a, b = apply_rule(w, BODY_V1), apply_rule(k.reshape(200, 5, 100), BODY_V1)
    # Both are computed in float64 (error ~1e-15) and rounded once to float32: at most 1 ulp apart.
    np.testing.assert_array_max_ulp(a, b, maxulp=1)
    assert not np.allclose(apply_rule(w, RAW_V1), apply_rule(k.reshape(200, 5, 100), RAW_V1))


def test_body_rule_centres_on_the_shoulders_and_scales_by_their_width():
    w = _random_windows(50, seed=3, dropout=0.0)
    out = apply_rule(w, BODY_V1).reshape(50, 5, 25, 4)
    mid = 0.5 * (out[..., LS, :3] + out[..., RS, :3])
    width = np.linalg.norm(out[..., LS, :2] - out[..., RS, :2], axis=-1)
    # Per window: the mean shoulder midpoint is the origin and the mean shoulder width is 1.
    np.testing.assert_allclose(mid.mean(axis=1), 0.0, atol=1e-6)
    np.testing.assert_allclose(width.mean(axis=1), 1.0, rtol=1e-6)
    np.testing.assert_array_equal(out[..., 3], w.reshape(50, 5, 25, 4)[..., 3].astype(np.float32))


def test_mirroring_commutes_with_the_body_rule():
    w = _random_windows(100, seed=4)
    np.testing.assert_array_equal(
        apply_rule(mirror_windows(w), BODY_V1), mirror_windows(apply_rule(w, BODY_V1))
    )


def test_a_keypoint_not_seen_reads_zero_whatever_it_carries():
    w = _random_windows(30, seed=5, dropout=0.0).reshape(30, 5, 25, 4)
    w[:, 2, 15, 3] = 0.0  # left wrist not seen on step 2; its coordinates are stale values
    other = w.copy()
    other[:, 2, 15, :3] = 0.0  # the same frame as synth writes it
    a, b = apply_rule(w.reshape(30, 5, 100), BODY_V1), apply_rule(other.reshape(30, 5, 100), BODY_V1)
    np.testing.assert_array_equal(a, b)
    assert np.all(a.reshape(30, 5, 25, 4)[:, 2, 15] == 0.0)


def test_a_window_without_both_shoulders_has_no_coordinates():
    w = _random_windows(10, seed=6, dropout=0.0).reshape(10, 5, 25, 4)
    w[:, :, LS, 3] = 0.0
    w[:, :3, RS, 3] = 0.0
    w[0, 4, LS, 3] = 0.9  # window 0 sees both shoulders on its last step only
    out = apply_rule(w.reshape(10, 5, 100), BODY_V1).reshape(10, 5, 25, 4)
    assert np.all(out[1:, ..., :3] == 0.0)
    np.testing.assert_array_equal(out[..., 3], w[..., 3].astype(np.float32))
    np.testing.assert_allclose(np.linalg.norm(out[0, 4, LS, :2] - out[0, 4, RS, :2]), 1.0, rtol=1e-6)


def test_augmentation_is_seeded_moves_only_seen_keypoints_and_keeps_test_windows():
    w = _random_windows(40, seed=7).astype(np.float32)
    a = augment_windows(w, np.random.default_rng(9))
    np.testing.assert_array_equal(a, augment_windows(w, np.random.default_rng(9)))
    k, ka = w.reshape(40, 5, 25, 4), a.reshape(40, 5, 25, 4)
    unseen = k[..., 3] == 0
    np.testing.assert_array_equal(ka[unseen], k[unseen])
    np.testing.assert_array_equal(ka[..., 3], k[..., 3])
    assert not np.allclose(ka[~unseen][:, :3], k[~unseen][:, :3])


def test_augmentation_reaches_training_windows_only(session):
    data = PolicyData.from_sessions([session])
    samples = data.samples["otp"]
    plain, augmented = FeatureRecipe(BODY_V1, False, "none"), FeatureRecipe(BODY_V1, True, "none")
    test_plain, _ = data.arrays("otp", samples, np.random.default_rng(0), training=False, recipe=plain)
    test_aug, _ = data.arrays("otp", samples, np.random.default_rng(0), training=False, recipe=augmented)
    train_aug, _ = data.arrays("otp", samples, np.random.default_rng(0), training=True, recipe=augmented)
    np.testing.assert_array_equal(test_plain, test_aug)
    assert not np.allclose(train_aug, test_plain)


def test_left_oversampling_manufactures_no_right_samples():
    rng = np.random.default_rng(0)
    w = rng.normal(size=(92, 5, 100)).astype(np.float32)
    labels = np.array([LEFT] * 30 + [MIDDLE] * 60 + [RIGHT] * 2, np.int64)
    out_w, out_labels = oversample_otp(w, labels, np.random.default_rng(1), mirror=False)
    assert np.bincount(out_labels, minlength=3).tolist() == [60, 60, 2]
    np.testing.assert_array_equal(out_w[:92], w)
    published = oversample_otp(w, labels, np.random.default_rng(1))[1]
    assert np.bincount(published, minlength=3).tolist() == [60, 60, 62]
    assert check_oversampling(True) == "published" and check_oversampling(False) == "none"
    with pytest.raises(ValueError, match="unknown OTP over-sampling 'mirror'"):
        check_oversampling("mirror")


def test_bundle_records_its_rule_and_old_bundles_keep_the_published_one(tmp_path):
    new = _bundle(tmp_path / "new", FeatureRecipe(BODY_V1, True, "left"))
    loaded = load_bundle(tmp_path / "new")
    assert loaded.feature_rule == BODY_V1 and loaded.version == new.version
    assert loaded.recipe == FeatureRecipe(BODY_V1, True, "left")
    manifest = json.loads((tmp_path / "new" / "manifest.json").read_text())
    assert manifest["feature_rule"] == BODY_V1 and manifest["recipe"]["augment_config"]["rotation_deg"] > 0
    old = json.loads((default_bundle_path() / "manifest.json").read_text())
    if "feature_rule" not in old:  # a bundle from before the rule was recorded
        assert load_bundle(default_bundle_path()).feature_rule == LEGACY_RULE


def test_a_bundle_with_an_unknown_rule_is_refused_by_name(tmp_path):
    _bundle(tmp_path / "b", FeatureRecipe(BODY_V1))
    path = tmp_path / "b" / "manifest.json"
    manifest = json.loads(path.read_text())
    manifest["feature_rule"] = "body-v9"
    manifest["version_id"] = _version_id(manifest)  # a consistent bundle from some later code
    path.write_text(json.dumps(manifest))
    with pytest.raises(BundleError, match="feature rule 'body-v9' is unknown to this code"):
        load_bundle(tmp_path / "b")


def test_unknown_rule_in_a_recipe_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown feature rule 'body'; this code knows raw-v1, body-v1"):
        FeatureRecipe("body")


def test_temporal_context_pads_the_same_way_from_a_session_and_from_a_runners_frames(session):
    """policy.temporal: the history of a row near the session start repeats row 0, as `pad_history`
    pads the frames a runner has kept; the summary features follow the window's feature rule."""
    from policy.temporal import CONTEXT_FEATURES, context_features, history_windows, pad_history

    pose = session.pose.astype(np.float32)  # as PolicyData keeps it
    rows = np.array([4, 10, 29, 30, 200])
    history = history_windows([pose], np.zeros(len(rows), np.int32), rows, 30)
    for h, row in zip(history, rows):
        np.testing.assert_array_equal(h, pad_history(pose[: row + 1], 30))
        np.testing.assert_array_equal(h[-5:], pose[row - 4 : row + 1])
    np.testing.assert_array_equal(history[0][:26], np.repeat(pose[:1], 26, axis=0))
    features = context_features(history, BODY_V1)
    assert features.shape == (len(rows), CONTEXT_FEATURES) and features.dtype == np.float32
    k = history.reshape(len(rows), 30, 25, 4).astype(np.float64)
    k[..., :3] = 1.7 * k[..., :3] + np.array([0.2, -0.1, 0.3])  # the whole body scaled and moved
    np.testing.assert_allclose(context_features(k.reshape(history.shape), BODY_V1), features, atol=1e-5)

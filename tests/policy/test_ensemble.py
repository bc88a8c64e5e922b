"""The `ensemble` model kind (policy.ensemble): exported trees equal scikit-learn's, the bundle holds and
serves the three members, old bundles still load, and training and serving read the same windows."""

from __future__ import annotations

import json
from dataclasses import replace

import numpy as np
import pytest

from policy.baseline import LogisticBaseline
from policy.bundle import BundleError, default_bundle_path, load_bundle, save_bundle
from policy.comparison import Boosting
from policy.dataset import PolicyData
from policy.ensemble import NumpyEnsemble, NumpyForest, boosting_features, member_arrays
from policy.features import BODY_V1, DEFAULT_RECIPE, FeatureRecipe, recipe_for_preset
from policy.fit import train_bundle
from policy.keypoints import KEYPOINT_INDEX
from policy.labels import CLASSIFIERS, LEFT, MIDDLE, RIGHT, classes_of
from policy.model import HandoverCNN
from policy.runner import BatchedPolicy, PolicyRunner
from policy.temporal import context_arrays
from policy.train import preset_named
from tests.policy.fake_sessions import Otp, make_session

LS, RS = KEYPOINT_INDEX["left_shoulder"], KEYPOINT_INDEX["right_shoulder"]
ENSEMBLE = FeatureRecipe(BODY_V1, augment=False, otp_oversampling="none", model="ensemble")


def _cue_data(n: int, num_classes: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    x = rng.normal(size=(n, 5, 100)).astype(np.float32)
    score = x[:, -1, 0] + 0.5 * x[:, 2, 7] - 0.3 * x[:, 0, 40]
    y = (score > 0).astype(np.int64) if num_classes == 2 else np.digitize(score, [-0.4, 0.6]).astype(np.int64)
    return x, y


@pytest.mark.parametrize("num_classes", [2, 3])
def test_exported_trees_give_scikit_learns_probabilities(num_classes):
    x, y = _cue_data(600, num_classes, seed=num_classes)
    boosting = Boosting.fit(x[:400], y[:400], seed=0, max_iter=30)
    forest = boosting.forest(num_classes)
    assert forest.depth > 0 and len(forest.roots) > num_classes  # several trees per output
    expected = boosting.probabilities(x[400:], num_classes)
    got = forest.probabilities(boosting_features(x[400:]))
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12)
    again = NumpyForest.from_arrays(forest.arrays())  # as a bundle stores it
    np.testing.assert_array_equal(again.probabilities(boosting_features(x[400:])), got)


def test_exported_trees_keep_the_columns_of_classes_training_never_saw():
    x, y = _cue_data(500, 2, seed=5)
    y = np.where(y == 1, LEFT, MIDDLE)  # an OTP training set without RIGHT
    forest = Boosting.fit(x, y, seed=0, max_iter=15).forest(3)
    probs = forest.probabilities(boosting_features(x))
    assert np.all(probs[:, RIGHT] == 0.0)
    np.testing.assert_allclose(probs.sum(axis=1), 1.0)


def test_broken_tree_arrays_are_refused():
    x, y = _cue_data(300, 2, seed=1)
    arrays = Boosting.fit(x, y, seed=0, max_iter=5).forest(2).arrays()
    arrays["left"] = arrays["left"] + 10_000
    with pytest.raises(ValueError, match="left points outside"):
        NumpyForest.from_arrays(arrays)


@pytest.fixture(scope="module")
def fitted():
    """Untrained CNNs and fitted logistic / boosting members for every classifier."""
    cnn, members = {}, {}
    for i, name in enumerate(CLASSIFIERS):
        n = len(classes_of(name))
        x, y = _cue_data(300, n, i)
        cnn[name] = (HandoverCNN(n).weights(), np.zeros(100), np.ones(100))
        logistic = LogisticBaseline.fit(x, y, n, iterations=30).numpy_model()
        members[name] = member_arrays(logistic, Boosting.fit(x, y, seed=0, max_iter=15).forest(n))
    return cnn, members


def test_an_ensemble_bundle_round_trips_and_averages_its_members(tmp_path, fitted):
    cnn, members = fitted
    saved = save_bundle(
        tmp_path / "b",
        cnn,
        preset={"name": "fast"},
        seed=0,
        training_data={},
        recipe=ENSEMBLE,
        members=members,
    )
    loaded = load_bundle(tmp_path / "b")
    assert loaded.version == saved.version and loaded.model_kind == "ensemble"
    assert loaded.manifest.format_version == 2 and loaded.recipe.model == "ensemble"
    assert loaded.manifest.recipe["model"] == "ensemble"
    x, _ = _cue_data(20, 2, seed=9)
    for name in CLASSIFIERS:
        model = loaded.numpy_models[name]
        assert isinstance(model, NumpyEnsemble)
        parts = model.member_probabilities(x)
        np.testing.assert_allclose(
            model.probabilities(x), (parts["cnn"] + parts["logistic"] + parts["hgb"]) / 3
        )
        np.testing.assert_array_equal(model.probabilities(x), saved.numpy_models[name].probabilities(x))
        assert set(loaded.weights[name]) == set(cnn[name][0])  # the CNN's tensors only (fine-tuning)
        loaded.torch_model(name)
    with np.load(tmp_path / "b" / "weights.npz", allow_pickle=False) as npz:
        assert npz["otp/hgb.threshold"].dtype == np.float64  # thresholds are not rounded to float32


def test_an_ensemble_bundle_with_a_member_missing_is_refused(tmp_path, fitted):
    cnn, members = fitted[0], dict(fitted[1])
    members["otp"] = {k: v for k, v in members["otp"].items() if not k.startswith("hgb.")}
    with pytest.raises(BundleError, match="ensemble members of classifier 'otp'"):
        save_bundle(
            tmp_path / "b", cnn, preset={}, seed=0, training_data={}, recipe=ENSEMBLE, members=members
        )


def test_format_1_bundles_still_load_as_cnn_bundles(tmp_path, fitted):
    shipped = json.loads((default_bundle_path() / "manifest.json").read_text())
    bundle = load_bundle(default_bundle_path())
    assert bundle.model_kind == shipped.get("model_kind", "cnn")
    if shipped["format_version"] == 1:
        assert bundle.recipe.model == "cnn"
    cnn, _ = fitted
    plain = save_bundle(tmp_path / "c", cnn, preset={}, seed=0, training_data={}, recipe=ENSEMBLE)
    assert plain.model_kind == "cnn" and plain.recipe.model == "cnn"  # no members: what it holds is recorded


def test_the_fast_preset_trains_the_ensemble_and_the_paper_preset_the_cnn():
    assert recipe_for_preset("fast") == DEFAULT_RECIPE and DEFAULT_RECIPE.model == "ensemble"
    assert recipe_for_preset("paper").model == "cnn"
    with pytest.raises(ValueError, match="unknown model 'forest'"):
        FeatureRecipe(model="forest")


@pytest.fixture(scope="module")
def session():
    """Fake episodes with LEFT and MIDDLE OTPs and dropped keypoints (zeros, as synth writes them)."""
    s = make_session("p1", 4, seed=2, otps=[Otp.LEFT, Otp.MIDDLE, Otp.LEFT, Otp.MIDDLE])
    k = s.pose.reshape(len(s), 25, 4)
    dropped = np.random.default_rng(0).random((len(s), 25)) < 0.05
    dropped[:, [LS, RS]] = False
    k[dropped] = 0.0
    return s


@pytest.mark.slow
@pytest.mark.parametrize("context", [None, "summary-cue-3s-v1"])
def test_a_trained_ensemble_serves_what_training_windows_give(tmp_path, session, context):
    """One feature rule for training and serving: the runner's probabilities for each row equal the
    bundle's models on the windows (and, with a context rule, the context vectors: `train --context`)
    training builds for the same rows."""
    recipe = replace(ENSEMBLE, augment=context is not None, context=context)
    data = PolicyData.from_sessions([session])
    bundle = train_bundle(data, tmp_path / "b", preset_named("fast"), progress=False, recipe=recipe)
    assert bundle.model_kind == "ensemble"
    bundle = load_bundle(tmp_path / "b")
    assert bundle.recipe == recipe and bundle.context_rule == context
    samples = data.samples["otp"]
    rng = np.random.default_rng(0)
    if context is None:
        trained, _ = data.arrays("otp", samples, rng, training=False, recipe=recipe)
        expected = bundle.numpy_models["otp"].probabilities(trained)
    else:
        trained, contexts, _ = context_arrays(data.poses, "otp", samples, rng, False, recipe)
        expected = bundle.numpy_models["otp"].probabilities(trained, contexts)
        assert len(bundle.members["otp"]["logistic.mean"]) == 500 + bundle.context_width
    runner, batched = PolicyRunner(bundle, "fetch1"), BatchedPolicy(bundle)
    served, served_batched = {}, {}
    for row, frame in enumerate(session.pose):
        step = runner.push(frame, 0.1 * row, "START_EPISODE")
        other = batched.step({"fetch2": (frame, 0.1 * row, "START_EPISODE")})["fetch2"]
        if step.ready:
            served[row] = step.outputs["otp"].probabilities
            served_batched[row] = other.outputs["otp"].probabilities
    for i, row in enumerate(samples.row):
        np.testing.assert_allclose(served[int(row)], expected[i], rtol=0, atol=1e-6)
        assert served_batched[int(row)] == served[int(row)]


def test_personalising_an_ensemble_adapts_the_cnn_and_keeps_the_other_ensembles(tmp_path, fitted):
    from policy.decision_log import logs_from_sessions
    from policy.personalise import PersonaliseConfig, personalise_bundle

    cnn, members = fitted
    base = save_bundle(
        tmp_path / "base", cnn, preset={}, seed=0, training_data={}, recipe=ENSEMBLE, members=members
    )
    log = logs_from_sessions([make_session("p1_x", 6, seed=3, otps=[Otp.MIDDLE] * 2 + [Otp.LEFT] * 4)])[0]
    config = PersonaliseConfig(max_seconds=1.0, max_epochs=1, threads=1)
    personal = load_bundle(personalise_bundle(base, [log], tmp_path / "p1", "p1", [5], config).path)
    assert personal.model_kind == "ensemble"
    assert personal.manifest.classifiers["otp"].model == "cnn"  # the adapted classifier: its CNN alone
    assert not isinstance(personal.numpy_models["otp"], NumpyEnsemble)
    x, _ = _cue_data(10, 2, seed=4)
    for name in ("episode_start", "transfer_start", "transfer_complete"):
        assert personal.manifest.classifiers[name].model == "ensemble"
        np.testing.assert_array_equal(
            personal.numpy_models[name].probabilities(x), base.numpy_models[name].probabilities(x)
        )


@pytest.mark.slow
def test_retraining_from_decision_logs_keeps_the_ensemble_kind(tmp_path):
    from policy.decision_log import logs_from_sessions
    from policy.retrain import retrain_bundle
    from policy.train import TrainPreset

    tiny = TrainPreset("tiny", learning_rate=3e-3, batch_size=256, max_epochs=1, patience=1)
    logs = logs_from_sessions(
        [make_session(f"p{i}_x", 4, seed=i, otps=[Otp.LEFT, Otp.MIDDLE] * 2) for i in range(2)]
    )
    bundle = load_bundle(retrain_bundle(logs, tmp_path / "r", tiny, progress=False, recipe=ENSEMBLE).path)
    assert bundle.model_kind == "ensemble"
    assert all(isinstance(m, NumpyEnsemble) for m in bundle.numpy_models.values())
    cnn_only = retrain_bundle(
        logs, tmp_path / "c", tiny, progress=False, recipe=replace(ENSEMBLE, model="cnn")
    )
    assert cnn_only.model_kind == "cnn"

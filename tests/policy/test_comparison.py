"""Gradient boosting and the ensemble beside the CNN in CV, the held-out-population evaluation and
its `cv --heldout` / `--by none` command line."""

from __future__ import annotations

import json

import numpy as np
import pytest

from policy.comparison import Boosting, check_models, compare_models
from policy.cv import cross_validate
from policy.dataset import PolicyData
from policy.fact_csv import write_fact_csv
from policy.features import RAW_V1, FeatureRecipe
from policy.heldout import heldout_evaluate, heldout_markdown
from policy.labels import LEFT, MIDDLE
from policy.train import preset_named
from server.cli import main
from tests.policy.fake_sessions import make_sessions

RAW = FeatureRecipe(RAW_V1, augment=False, otp_oversampling="none")


def test_boosting_learns_a_clear_cue_and_keeps_the_class_columns():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(400, 5, 100)).astype(np.float32)
    y = np.where(x[:, -1, 0] > 0, LEFT, MIDDLE).astype(np.int64)  # RIGHT never seen in training
    model = Boosting.fit(x[:300], y[:300], seed=0)
    probs = model.probabilities(x[300:], 3)
    assert probs.shape == (100, 3) and np.all(probs[:, 2] == 0.0)
    np.testing.assert_allclose(probs.sum(axis=1), 1.0)
    assert np.mean(probs.argmax(axis=1) == y[300:]) > 0.9


def test_the_ensemble_averages_the_three_models():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(200, 5, 100)).astype(np.float32)
    y = (x[:, -1, 0] > 0).astype(np.int64)
    sure_wrong = np.stack([y, 1 - y], axis=1).astype(float)  # the CNN puts probability 1 on the wrong class
    got = compare_models(["ensemble"], x[:150], y[:150], x[150:], 2, sure_wrong[150:])
    assert set(got) == {"logistic", "hgb", "ensemble"}
    # Two good models outvote one certain wrong one wherever both are confident enough.
    assert np.mean(got["ensemble"] == y[150:]) > 0.5
    with pytest.raises(ValueError, match="unknown model 'xgb'"):
        check_models(["xgb"])


@pytest.fixture(scope="module")
def train_data():
    return PolicyData.from_sessions(make_sessions(5, episodes=3))


@pytest.mark.slow
def test_cv_scores_every_model_per_fold(train_data):
    result = cross_validate(
        train_data,
        "participant",
        preset_named("fast"),
        classifiers=["otp"],
        folds=[0],
        progress=False,
        threads=1,
        recipe=RAW,
        models=["hgb", "ensemble"],
    )
    score = result.scores["otp"]
    assert len(score.baseline_fold_accuracies) == 1  # the ensemble needs the logistic baseline
    assert set(score.model_fold_accuracies) == {"hgb", "ensemble"}
    assert all(len(v) == 1 and all(0.0 <= a <= 1.0 for a in v) for v in score.model_fold_accuracies.values())
    assert np.mean(score.model_fold_accuracies["hgb"]) > 0.8  # the lean is a clear OTP cue


@pytest.mark.slow
def test_heldout_trains_on_one_population_and_scores_the_other(train_data):
    test = PolicyData.from_sessions(make_sessions(2, episodes=3, seed=100))
    result = heldout_evaluate(
        train_data,
        test,
        preset_named("fast"),
        recipe=RAW,
        models=["logistic", "hgb"],
        classifiers=["transfer_start", "otp"],
        threads=1,
        progress=False,
    )
    assert set(result.accuracy) == {"transfer_start", "otp"}
    assert set(result.accuracy["otp"]) == {"cnn", "logistic", "hgb"}
    assert set(result.otp_per_session["cnn"]) == {"p1", "p2"}
    assert result.accuracy["transfer_start"]["logistic"] > 0.8
    assert "| `otp` |" in heldout_markdown(result)


def test_cv_heldout_command_writes_the_heldout_section(tmp_path, capsys):
    train_dir, held_dir = tmp_path / "train", tmp_path / "held"
    for folder, seed in ((train_dir, 0), (held_dir, 50)):
        folder.mkdir()
        for session in make_sessions(2, episodes=2, seed=seed):
            write_fact_csv(session, folder / f"{session.name}.csv")
    out = tmp_path / "h.json"
    args = [
        "cv",
        str(train_dir),
        "--by",
        "none",
        "--heldout",
        str(held_dir),
        "--classifier",
        "otp",
        "--models",
        "hgb",
        "--features",
        "raw-v1",
        "--threads",
        "1",
        "--quiet",
        "--json",
        str(out),
    ]
    assert main(args) == 0
    report = json.loads(out.read_text())
    assert report["features"]["rule"] == "raw-v1" and set(report["heldout"]["accuracy"]["otp"]) == {
        "cnn",
        "hgb",
    }
    assert "Held-out population: 2 sessions" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="--by none needs --heldout DIR"):
        main(["cv", str(train_dir), "--by", "none"])

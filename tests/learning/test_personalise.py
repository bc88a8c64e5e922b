"""Personalisation: bounded adaptation, provenance of the participant bundle, the per-fifth evaluation."""

from __future__ import annotations

import numpy as np
import pytest

from policy.bundle import load_bundle
from policy.decision_log import logs_from_sessions
from policy.fact_schema import Otp
from policy.personalise import PersonaliseConfig, adaptation_set, personalise_bundle, recency_weights
from policy.personalise_eval import evaluate_personalisation, personalisation_markdown
from policy.train import TrainPreset
from tests.learning.bundles import eager_bundle
from tests.policy.fake_sessions import make_session

TINY = TrainPreset("tiny", learning_rate=3e-3, batch_size=256, max_epochs=2, patience=1)
QUICK = PersonaliseConfig(max_seconds=1.0, max_epochs=2, threads=1)


def _drifting(name: str, seed: int):
    """Ten episodes: MIDDLE first, then LEFT (a participant whose preference drifts)."""
    return make_session(name, 10, seed=seed, otps=[Otp.MIDDLE] * 4 + [Otp.LEFT] * 6)


def test_recency_weights_halve_every_half_life():
    assert recency_weights(np.array([0.0, 4.0, 8.0]), 4.0).tolist() == [0.25, 0.5, 1.0]
    assert recency_weights(np.array([0.0, 8.0]), 0).tolist() == [1.0, 1.0]


def test_adaptation_uses_only_earlier_episodes():
    log = logs_from_sessions([_drifting("p1_x", 0)])[0]
    data = adaptation_set([log], "otp", [5], QUICK)
    assert data.episodes == 5 and len(data.y) == 5 * 2 * 50  # 2 starts x 50 steps per episode
    assert data.w.max() == 1.0 and data.w.min() < 1.0


def test_personalised_bundle_records_base_participant_and_episodes(tmp_path):
    base = load_bundle(eager_bundle(tmp_path / "base"))
    log = logs_from_sessions([_drifting("p4_x", 1)])[0]
    bundle = personalise_bundle(base, [log], tmp_path / "p4", "p4", [6], QUICK)
    data = load_bundle(tmp_path / "p4").manifest.training_data
    assert bundle.manifest.parent_version == base.version and bundle.version != base.version
    assert data["participant"] == "p4" and data["before_episode"] == [6] and data["sessions"] == ["p4_x"]
    assert data["adaptation"]["otp"]["episodes"] == 6 and data["seconds"] < 30
    # Only the OTP classifier changes by default.
    for key, array in base.weights["episode_start"].items():
        assert np.array_equal(bundle.weights["episode_start"][key], array)
    assert any(not np.array_equal(bundle.weights["otp"][k], a) for k, a in base.weights["otp"].items())


def test_unknown_method_is_refused():
    with pytest.raises(ValueError, match="unknown personalisation method 'magic'"):
        PersonaliseConfig(method="magic")


def test_per_fifth_evaluation_shape_and_first_fifth_equals_generic():
    logs = logs_from_sessions([_drifting(f"p{i}_x", i) for i in range(2)])
    result = evaluate_personalisation(
        logs,
        TINY,
        {"prior": PersonaliseConfig(method="prior", threads=1)},
        folds=2,
        progress=False,
        threads=1,
    )
    assert result.generic.total == [400] * 5  # 2 participants x 2 episodes x 2 starts x 50 steps
    assert result.personalised["prior"].percent[0] == result.generic.percent[0]
    text = personalisation_markdown(result)
    assert "| paper, generic (published) | 92.2 | 81.6 | 71.6 | 71.4 | 76.5 |" in text
    assert "| personalised (prior) |" in text

"""The server on the real policy runtime: a model bundle (untrained, biased to "go") behind a LiveSession."""

from __future__ import annotations

import asyncio
import sqlite3

import pytest

from policy.bundle import load_bundle
from policy.vocabulary import DecisionPoint, Primitive
from server.policy_port import PolicyFactory
from tests.learning.bundles import eager_bundle
from tests.server.live_fakes import AT_STORAGE, Rig, make_settings


@pytest.fixture(scope="module")
def bundle_path(tmp_path_factory):
    return eager_bundle(tmp_path_factory.mktemp("bundle") / "eager")


def test_factory_loads_the_bundle_and_applies_threshold_overrides(bundle_path):
    factory = PolicyFactory("bundle", bundle_path, {"otp": [0.2, 0.2, 0.2]}, vote_window_s=0.3)
    runner = factory.for_robot("r1")
    assert factory.model_version == load_bundle(bundle_path).version
    assert runner.thresholds["otp"] == (0.2, 0.2, 0.2) and runner.vote_window_s == 0.3


def test_a_bad_threshold_override_is_refused_with_the_classifier_named(bundle_path):
    with pytest.raises(ValueError, match="otp"):
        PolicyFactory("bundle", bundle_path, {"otp": [0.5]}, None).for_robot("r1")


def test_live_session_proposes_from_the_model_and_records_its_version(bundle_path, tmp_path):
    factory = PolicyFactory("bundle", bundle_path, {}, None)
    rig = Rig(make_settings(tmp_path, policy="bundle", model_path=bundle_path))
    rig.live.policy = factory.for_robot("r1")
    try:
        rig.feed(12, **AT_STORAGE)  # a 5-step window, then votes over 0.5 s
        proposal = rig.live.proposal
        assert proposal is not None and proposal.decision_point == DecisionPoint.START_EPISODE
        assert proposal.primitive == Primitive.APPROACH and proposal.model_version == factory.model_version
        assert sum(proposal.probabilities["otp"]) == pytest.approx(1.0, abs=1e-5)
        asyncio.run(rig.live.approve("tab1", proposal.id))
        rig.recorder.flush()
        with sqlite3.connect(rig.settings.database) as conn:
            versions = {v for (v,) in conn.execute("SELECT DISTINCT model_version FROM predictions")}
            classifiers = {c for (c,) in conn.execute("SELECT DISTINCT classifier FROM predictions")}
        assert versions == {factory.model_version} and classifiers == {"episode_start", "otp"}
        assert rig.link.names() == ["APPROACH"]
    finally:
        rig.close()

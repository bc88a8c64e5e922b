"""Simulated populations: settings as a config, the default population unchanged, train and held-out
populations drawn with different settings, bodies and cameras that the body-normalised features absorb."""

from __future__ import annotations

import json
from dataclasses import fields

import numpy as np
import pytest

from policy.features import BODY_V1, apply_rule
from policy.keypoints import KEYPOINT_INDEX
from robot_bridge.sim.body import NUM_CHANNELS, BodyRenderer, Ch
from robot_bridge.sim.participant import ParticipantProfile
from robot_bridge.sim.population import DEFAULT, HELDOUT, POPULATIONS, TRAIN, Population, population_named
from server.cli import main


def _profiles(population: Population, n: int = 60) -> list[ParticipantProfile]:
    return [ParticipantProfile.sample(np.random.default_rng([i, 0]), i, population) for i in range(n)]


def test_the_default_population_draws_what_the_simulator_always_drew():
    for i in range(20):
        a = ParticipantProfile.sample(np.random.default_rng([i, 0]), i)
        b = ParticipantProfile.sample(np.random.default_rng([i, 0]), i, DEFAULT)
        assert a == b and a.population == "default" and a.roll_deg == 0.0 and a.idiosyncratic_cue is None
        assert "roll_deg" not in a.as_dict()  # its truth sidecars keep their bytes


def test_train_and_heldout_have_different_settings_and_profiles_stay_in_range():
    assert {"default", "train", "heldout"} <= set(POPULATIONS)
    differing = [f.name for f in fields(Population) if getattr(TRAIN, f.name) != getattr(HELDOUT, f.name)]
    assert len(differing) >= 15
    for population in (TRAIN, HELDOUT):
        profiles = _profiles(population)
        for p in profiles:
            assert p.population == population.name
            for name in (
                "body_scale",
                "depth",
                "roll_deg",
                "aspect",
                "shoulder_scale",
                "arm_scale",
                "cue_lead_s",
            ):
                low, high = getattr(population, name)
                assert low <= getattr(p, name) <= high, (name, getattr(p, name))
        assert any(p.idiosyncratic_cue for p in profiles)
        assert {p.idiosyncratic_cue for p in profiles} - {None} <= set(population.idiosyncratic_cues)
        left = sum(p.handedness == "left" for p in profiles) / len(profiles)
        assert 0.0 < left < 0.5


def test_a_population_is_a_json_config_and_bad_settings_are_named(tmp_path):
    path = tmp_path / "pop.json"
    path.write_text(json.dumps({**HELDOUT.as_dict(), "name": "mine", "body_scale": [0.5, 0.6]}))
    mine = population_named(str(path))
    assert mine.name == "mine" and mine.body_scale == (0.5, 0.6) and mine.depth == HELDOUT.depth
    path.write_text(json.dumps({"name": "x", "body_size": [1, 2]}))
    with pytest.raises(ValueError, match="unknown setting"):
        population_named(str(path))
    with pytest.raises(ValueError, match="body_scale must be \\(low, high\\)"):
        Population("x", body_scale=(1.2, 0.8))
    with pytest.raises(ValueError, match="unknown population 'nope'"):
        population_named("nope")


def _channels(n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    c = np.zeros((n, NUM_CHANNELS))
    c[:, Ch.CRAFT] = 1.0
    c[:, Ch.RAISE_R] = rng.uniform(0, 1, n)
    c[:, Ch.YAW] = rng.uniform(-0.5, 0.5, n)
    return c


def _renderer(**kw) -> BodyRenderer:
    base = dict(seed=1, scale=1.0, offset=(0.0, 0.0), jitter=0.005, craft_amplitude=1.0, dropout_rate=0.02)
    return BodyRenderer(**{**base, **kw}, pose_rate_hz=15.0)


def test_body_size_and_camera_placement_vanish_under_the_body_rule():
    frames, channels = np.arange(50), _channels(50)
    near = _renderer().render_many(channels, frames)
    far = _renderer(scale=0.7, offset=(0.1, 0.15), depth=0.3).render_many(channels, frames)
    assert not np.allclose(near[..., :3], far[..., :3])
    w_near, w_far = near.reshape(10, 5, 100), far.reshape(10, 5, 100)
    # Same noise, same dropouts; only the camera differs. float64 maths, one float32 rounding.
    np.testing.assert_allclose(apply_rule(w_near, BODY_V1), apply_rule(w_far, BODY_V1), atol=2e-6)


def test_roll_aspect_and_proportions_change_the_body():
    frames, channels = np.arange(20), _channels(20)
    plain = _renderer().render_many(channels, frames)
    for kw in (dict(roll_deg=8.0), dict(aspect=1.08), dict(shoulder_scale=1.15), dict(arm_scale=0.9)):
        other = _renderer(**kw).render_many(channels, frames)
        assert not np.allclose(
            apply_rule(plain.reshape(4, 5, 100), BODY_V1), apply_rule(other.reshape(4, 5, 100), BODY_V1)
        )
    wide = _renderer(shoulder_scale=1.15).render_many(channels, frames)
    ls, rs = KEYPOINT_INDEX["left_shoulder"], KEYPOINT_INDEX["right_shoulder"]
    seen = (plain[:, ls, 3] > 0) & (plain[:, rs, 3] > 0)
    ratio = (wide[seen, ls, 0] - wide[seen, rs, 0]) / (plain[seen, ls, 0] - plain[seen, rs, 0])
    np.testing.assert_allclose(ratio, 1.15, rtol=1e-9)


def test_synth_population_option_writes_the_population_into_the_truth(tmp_path, capsys):
    assert (
        main(
            [
                "synth",
                "--participants",
                "1",
                "--minutes",
                "1",
                "--out",
                str(tmp_path),
                "--population",
                "heldout",
                "--workers",
                "1",
            ]
        )
        == 0
    )
    truth = json.loads((tmp_path / "p01_sim.truth.json").read_text())
    assert truth["population"]["name"] == "heldout" and truth["profile"]["population"] == "heldout"
    with pytest.raises(SystemExit, match="synth: error: unknown population 'nope'"):
        main(["synth", "--out", str(tmp_path / "x"), "--population", "nope"])

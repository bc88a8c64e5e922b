"""Closed-loop simulated sessions: the policy in the loop, conditions, the failure mode, online personalisation."""

from __future__ import annotations

import pytest

from policy.bundle import load_bundle
from policy.personalise import PersonaliseConfig
from robot_bridge.sim.study import StudyConfig, run_session
from robot_bridge.sim.study_report import study_markdown, summary_row
from server.cli import main
from tests.learning.bundles import eager_bundle


@pytest.fixture(scope="module")
def untrained_bundle(tmp_path_factory):
    return eager_bundle(tmp_path_factory.mktemp("bundle") / "untrained")


def test_teleop_reference_session_scores_episodes():
    result = run_session(0, None, StudyConfig(condition="teleop", minutes=6), seed=3)
    assert result.episodes >= 2
    assert result.versions == ["teleoperator"]
    row = summary_row([result])
    assert 0 <= row["bad_pct"] <= 100 and row["episode_length_s"] > 20


@pytest.mark.parametrize("condition", ["auto", "assist"])
def test_policy_in_the_loop_records_its_version(untrained_bundle, condition):
    bundle = load_bundle(untrained_bundle)
    result = run_session(1, bundle, StudyConfig(condition=condition, minutes=5), seed=3)
    assert result.versions == [bundle.version]
    if condition == "assist":
        assert result.actions["proposals"] > 0
        assert result.actions["approved"] + result.actions["otp_changed"] + result.actions["rejected"] > 0
    assert "| paper, autonomous | 16 |" in study_markdown(condition, [result])


def test_online_personalisation_hot_swaps_the_runner(untrained_bundle):
    bundle = load_bundle(untrained_bundle)
    config = StudyConfig(condition="assist", minutes=8, personalise_every_min=3)
    result = run_session(0, bundle, config, seed=3, personalise_config=PersonaliseConfig(max_seconds=2, max_epochs=2))
    assert result.actions["hot_swaps"] >= 1
    assert result.versions[0] == bundle.version and len(set(result.versions)) == len(result.versions)


def test_simstudy_command_prints_the_table(untrained_bundle, capsys):
    code = main(["simstudy", "--participants", "1", "--condition", "auto", "--minutes", "3", "--blind-retract",
                 "--model", str(untrained_bundle), "--workers", "1", "--quiet"])  # fmt: skip
    assert code == 0
    out = capsys.readouterr().out
    assert "| auto blind retract | 1 |" in out


def test_simstudy_refuses_a_missing_model(tmp_path):
    with pytest.raises(SystemExit, match="not a model bundle"):
        main(["simstudy", "--participants", "1", "--model", str(tmp_path), "--quiet"])

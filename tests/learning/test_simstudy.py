"""Closed-loop simulated sessions: the policy in the loop (through the console), the teleop reference, online
personalisation through the console's hot swap, the study tables."""

from __future__ import annotations

import pytest

from policy.bundle import load_bundle
from policy.personalise import PersonaliseConfig
from robot_bridge.sim.synth import session_seed, simulate_session
from server.cli import main
from server.studies.report import study_markdown, summary_row
from server.studies.runner import run_session
from server.studies.session import StudyConfig, study_seed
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


@pytest.mark.slow
@pytest.mark.parametrize("condition", ["assist", "auto"])
def test_online_personalisation_hot_swaps_the_console_session(untrained_bundle, condition):
    """Every 3 simulated minutes the OTP classifier is adapted and swapped into the LiveSession (hot_swap)."""
    bundle = load_bundle(untrained_bundle)
    config = StudyConfig(condition=condition, minutes=8, personalise_every_min=3)
    result = run_session(
        2, bundle, config, seed=4, personalise_config=PersonaliseConfig(max_seconds=2, max_epochs=2)
    )
    assert result.actions["hot_swaps"] >= 1
    assert len(result.versions) == 1 + result.actions["hot_swaps"]
    assert result.versions[0] == bundle.version and len(set(result.versions)) == len(result.versions)


@pytest.mark.slow
def test_simstudy_adapts_after_every_episode_and_the_next_episode_runs_the_swapped_model(
    untrained_bundle, tmp_path, capsys
):
    """`--personalise-after-episodes 1` with the recommended prior: after each finished episode the OTP
    classifier is adapted on all earlier ones and hot-swapped; the episode after it began with that version."""
    import json

    out = tmp_path / "online.json"
    args = ["simstudy", "--participants", "2", "--condition", "auto", "--minutes", "5", "--workers", "2"]
    args += [
        "--model",
        str(untrained_bundle),
        "--quiet",
        "--json",
        str(out),
        "--personalise-after-episodes",
        "1",
    ]
    assert main([*args, "--personalise-variant", "method=prior,prior_half_life=2"]) == 0
    assert "| auto personalised/1 episode (method=prior,prior_half_life=2) | 2 |" in capsys.readouterr().out
    run = json.loads(out.read_text())
    base = load_bundle(untrained_bundle).version
    for session in run["sessions"]:
        log, versions = session["episode_log"], session["versions"]
        assert len(log) == session["episodes"] >= 3
        assert session["actions"]["hot_swaps"] == len(log)  # one adaptation after each finished episode
        assert versions[0] == base and len(set(versions)) == len(versions) == len(log) + 1
        assert [e["version"] for e in log] == versions[: len(log)]  # episode k ran the k-th swapped model
    assert sum(run["summary"]["by_fifth"]["episodes"]) == run["summary"]["episodes"]
    assert main(["simstudy-table", str(out)]) == 0
    assert "| wrong side %, fifths 1-5 |" in capsys.readouterr().out


def test_simstudy_command_prints_the_table(untrained_bundle, capsys):
    code = main(
        [
            "simstudy",
            "--participants",
            "1",
            "--condition",
            "auto",
            "--minutes",
            "3",
            "--model",
            str(untrained_bundle),
            "--workers",
            "1",
            "--quiet",
        ]
    )
    assert code == 0
    out = capsys.readouterr().out
    assert "| auto | 1 |" in out


def test_simstudy_refuses_a_missing_model(tmp_path):
    with pytest.raises(SystemExit, match="not a model bundle"):
        main(["simstudy", "--participants", "1", "--model", str(tmp_path), "--quiet"])


def test_study_participants_are_not_the_ones_synthesised_for_training():
    """`synth --seed 0` made the default bundle's data; `simstudy --seed 0` must meet new people."""
    assert all(study_seed(0, i) != session_seed(0, i) for i in range(16))
    study = run_session(0, None, StudyConfig(condition="teleop", minutes=4), seed=0)
    synthesised, truth = simulate_session(0, 4, 0)
    assert study.participant == truth["profile"]["code"] == "p01"  # same name, another person
    first_ready = truth["episodes"][0]["start"]["ready"]
    assert study.start_minus_ready_s and study.start_minus_ready_s[0] != pytest.approx(
        truth["episodes"][0]["start"]["action"] - first_ready
    )


def test_episode_start_timing_separates_false_alarms_from_anticipation(untrained_bundle):
    """A model that says "go" at once sets off while the participant still crafts: counted as such.
    (Through the console, auto mode acts once the simulated operator armed it at the participant's first cue.)"""
    result = run_session(1, load_bundle(untrained_bundle), StudyConfig(condition="auto", minutes=6), seed=3)
    assert len(result.start_minus_ready_s) == result.episodes >= 2
    early = [lead for lead in result.start_minus_ready_s if lead < 0]
    assert result.started_while_crafting >= 1 and len(early) >= result.started_while_crafting
    assert result.interrupted >= 1
    assert (
        result.interrupted <= sum(result.interruptions.values())
        and result.interruptions["start_episode"] >= 1
    )
    row = summary_row([result])
    assert row["start_minus_ready_median_s"] < -5 and row["started_while_crafting_pct"] > 0


def test_simstudy_table_puts_several_runs_in_one_table(untrained_bundle, tmp_path, capsys):
    for name, extra in (("plain", []), ("hysteresis", ["--rearm-p", "0.3"])):
        assert (
            main(
                [
                    "simstudy",
                    "--participants",
                    "1",
                    "--minutes",
                    "3",
                    "--model",
                    str(untrained_bundle),
                    "--workers",
                    "1",
                    "--quiet",
                    "--label",
                    name,
                    "--json",
                    str(tmp_path / f"{name}.json"),
                    *extra,
                ]
            )
            == 0
        )
    capsys.readouterr()
    assert main(["simstudy-table", str(tmp_path / "hysteresis.json"), str(tmp_path / "plain.json")]) == 0
    out = capsys.readouterr().out
    assert out.index("| hysteresis | 1 |") < out.index("| plain | 1 |")
    assert "| paper, autonomous | 16 |" in out and "started while crafting %" in out
    assert "interrupted at start / transfer / complete %" in out
    (tmp_path / "broken.json").write_text("{}")
    with pytest.raises(SystemExit, match="broken.json: not a simstudy --json file"):
        main(["simstudy-table", str(tmp_path / "broken.json")])


def test_the_assist_operator_needs_a_moment_to_notice_a_cue():
    """An approval pending when the participant starts to signal does not go through at the cue's first frame."""
    import numpy as np

    from policy.fact_schema import Otp
    from policy.vocabulary import DecisionAction, DecisionPoint
    from server.studies.assist_operator import AssistOperator
    from tests.sim.helpers import run_until, world

    w = world(distractor_rate_per_min=0.01, dropout_rate=0.0)
    config = StudyConfig(condition="assist")
    operator = AssistOperator(w, config, np.random.default_rng(0))
    start = DecisionPoint.START_EPISODE
    run_until(w, lambda: w.participant.visible_cue(w.t) is not None, dt=0.1)
    operator.pending = (start, Otp.MIDDLE, w.t, w.t)  # answer due now, the cue just began
    assert operator.step(w.t, start)[0] == DecisionAction.REJECT
    run_until(w, lambda: w.t - w.participant.visible_cue(w.t)[1] >= config.cue_perception_s, dt=0.1)
    operator.pending = (start, Otp.MIDDLE, w.t, w.t)
    assert operator.step(w.t, start)[0] in (DecisionAction.APPROVE, DecisionAction.CHANGE_OTP)

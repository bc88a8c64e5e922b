"""`simstudy` through the console: the real LiveSession's rules decide what the simulated robot does."""

from __future__ import annotations

import json

import pytest

from policy.bundle import load_bundle
from server.cli import main
from server.studies.console import console_settings, run_console_session
from server.studies.report import study_markdown, summary_row
from server.studies.runner import run_study
from server.studies.session import SessionResult, StudyConfig
from tests.learning.bundles import eager_bundle


@pytest.fixture(scope="module")
def bundle_dir(tmp_path_factory):
    return eager_bundle(tmp_path_factory.mktemp("bundle") / "untrained")


@pytest.fixture(scope="module")
def bundle(bundle_dir):
    return load_bundle(bundle_dir)


def test_the_console_grace_period_decides_when_the_simulated_robot_sets_off(bundle):
    """Auto mode: a proposal executes at created + grace_period_s (LiveSession's rule, not the simulator's).
    Everything before the first proposal is the same in both runs, so the first start moves by the difference."""
    config = StudyConfig(condition="auto", minutes=2)
    short = run_console_session(
        1, bundle, config, seed=3, settings=console_settings(config, grace_period_s=1.0)
    )
    long = run_console_session(
        1, bundle, config, seed=3, settings=console_settings(config, grace_period_s=9.0)
    )
    assert short.actions["arms"] >= 1 and short.actions["proposals_executed"] >= 1
    assert long.start_minus_ready_s[0] - short.start_minus_ready_s[0] == pytest.approx(8.0, abs=0.11)


def test_assist_counts_match_the_console_resolutions(bundle):
    """What the simulated operator did is what the console recorded as the proposals' statuses."""
    result = run_console_session(2, bundle, StudyConfig(condition="assist", minutes=4), seed=3)
    a = result.actions
    assert a["proposals"] > 0 and a["rejected"] > 0
    assert a["rejected"] == a["proposals_rejected"]
    assert a["proposals"] == sum(v for k, v in a.items() if k.startswith("proposals_"))
    assert a["approved"] + a["otp_changed"] <= a["proposals_executed"] + a["proposals_superseded"]


def test_the_rejection_hysteresis_lowers_the_operators_work_in_the_loop(bundle):
    plain = run_console_session(2, bundle, StudyConfig(condition="assist", minutes=4), seed=3)
    rearm = run_console_session(2, bundle, StudyConfig(condition="assist", minutes=4, rearm_p=0.2), seed=3)
    assert rearm.actions["proposals"] < plain.actions["proposals"]


def test_workload_per_episode_from_hand_counted_sessions():
    def session(episodes, proposals, rejected, otp_changed, manual):
        return SessionResult(
            "p",
            "m",
            "assist",
            episodes,
            0,
            0,
            0,
            0,
            0,
            0,
            {},
            [],
            [],
            [],
            actions={
                "proposals": proposals,
                "rejected": rejected,
                "otp_changed": otp_changed,
                "manual": manual,
            },
        )

    row = summary_row([session(4, 10, 3, 1, 0), session(6, 5, 2, 1, 2)])
    assert row["workload"] == {
        "proposals_per_episode": 1.5,
        "rejected_per_episode": 0.5,
        "otp_changed_per_episode": 0.2,
        "manual_per_episode": 0.2,
        "rejected_pct": pytest.approx(100 / 3),
    }
    assert "| assist | 1.50 | 0.50 | 0.20 | 0.20 | 33.3 |" in study_markdown(
        "assist", [session(4, 10, 3, 1, 0), session(6, 5, 2, 1, 2)]
    )


def test_the_console_loop_runs_auto_and_assist_only(bundle):
    with pytest.raises(ValueError, match="auto or assist, not 'teleop'"):
        run_console_session(0, bundle, StudyConfig(condition="teleop", minutes=1))
    with pytest.raises(ValueError, match="personalisation needs a policy in the loop"):
        run_study(
            1, None, StudyConfig(condition="teleop", minutes=1, personalise_every_min=1), progress=False
        )


def test_simstudy_runs_assist_through_the_console(bundle_dir, tmp_path, capsys):
    """The command has one implementation of the modes: its counts are the console's proposal resolutions."""
    common = [
        "simstudy",
        "--participants",
        "1",
        "--condition",
        "assist",
        "--minutes",
        "2",
        "--workers",
        "1",
        "--quiet",
        "--model",
        str(bundle_dir),
    ]
    assert main([*common, "--json", str(tmp_path / "console.json"), "--rearm-p", "0.3"]) == 0
    out = capsys.readouterr().out
    assert "| assist | 1 |" in out and "proposals rejected %" in out
    actions = json.loads((tmp_path / "console.json").read_text())["sessions"][0]["actions"]
    assert actions["rejected"] == actions["proposals_rejected"]
    for gone in ("--own-loop", "--blind-retract"):
        with pytest.raises(SystemExit):
            main([*common, gone])


def test_the_console_log_keeps_the_decisions_as_retraining_reads_them():
    """Online personalisation learns from what the console published: session times, decision points (a manual
    primitive's from the primitive), the proposal's time; APPROACH / REACH sent are the observer's episode starts."""
    from policy.decision_log import LoggedDecision
    from policy.fact_schema import Otp
    from policy.vocabulary import DecisionPoint, Primitive
    from server.api_models import DecisionMsg, Mode, ProposalMsg, ProposalStatus
    from server.api_models.proposals import DecisionView, ProposalView
    from server.studies.console import START_CLOCK, ConsoleLog, SimClock

    log = ConsoleLog(SimClock(), episode=lambda: 4)
    proposal = ProposalView(
        id="p1",
        robot_id="sim",
        session_id=None,
        decision_point=DecisionPoint.START_TRANSFER,
        primitive=Primitive.REACH,
        otp=Otp.LEFT,
        confidence=0.9,
        probabilities={},
        model_version="m",
        mode=Mode.ASSIST,
        created_at=START_CLOCK + 28.5,
        expires_at=None,
        execute_at=None,
        status=ProposalStatus.PENDING,
        resolved_at=None,
    )
    log.publish(ProposalMsg(proposal=proposal))
    log.publish(ProposalMsg(proposal=proposal.model_copy(update={"status": ProposalStatus.EXECUTED})))

    def decision(created_s, action, proposal_id, proposed, executed):
        return DecisionMsg(
            decision=DecisionView(
                id=1,
                session_id=None,
                proposal_id=proposal_id,
                created_at=START_CLOCK + created_s,
                actor="sim-operator",
                action=action,
                proposed_primitive=proposed[0],
                proposed_otp=proposed[1],
                executed_primitive=executed[0],
                executed_otp=executed[1],
                reaction_time_s=None,
            )
        )

    log.publish(decision(30.0, "change_otp", "p1", ("REACH", "LEFT"), ("REACH", "RIGHT")))
    log.publish(decision(95.0, "manual", None, (None, None), ("RETRACT", None)))
    log.publish(decision(96.0, "hold", None, (None, None), ("HOLD", None)))
    assert log.decisions == [
        LoggedDecision(30.0, "change_otp", "START_TRANSFER", "REACH", "LEFT", "REACH", "RIGHT", "p1", 28.5),
        LoggedDecision(95.0, "manual", "TRANSFER_COMPLETE", None, None, "RETRACT", None, None, None),
        LoggedDecision(96.0, "hold", None, None, None, "HOLD", None, None, None),
    ]
    assert log.starts == [(30.0, DecisionPoint.START_TRANSFER, 4)]
    assert log.counts()["proposals_executed"] == 1 and log.counts()["proposals_pending"] == 0


def test_online_personalisation_is_due_once_per_period():
    from server.studies.online import OnlinePersonalisation

    assert OnlinePersonalisation.for_study(None, StudyConfig(condition="assist"), None, "p01") is None
    online = OnlinePersonalisation.for_study(
        None, StudyConfig(condition="assist", personalise_every_min=3), None, "p01"
    )
    due = [t for t in range(0, 601, 10) if online.due(float(t))]
    assert due == [180, 360, 540]


def test_online_personalisation_after_every_n_episodes():
    """`personalise_after_episodes` N: due when the finished episodes reach N, 2N, ... (once each, even when
    the count jumps), from the first episode on; the time schedule keeps its 3-episode minimum."""
    from policy.personalise import PersonaliseConfig
    from server.studies.online import MIN_EPISODES, OnlinePersonalisation, default_config

    online = OnlinePersonalisation.for_study(
        None, StudyConfig(condition="auto", personalise_after_episodes=2), None, "p01"
    )
    assert online.min_episodes == 1 and online.config == default_config()
    finished = [0, 1, 2, 2, 3, 4, 4, 7, 7, 8]
    expected = [False, False, True, False, False, True, False, True, False, True]
    assert [online.due(60.0 * i, n) for i, n in enumerate(finished)] == expected
    every = OnlinePersonalisation.for_study(
        None, StudyConfig(condition="auto", personalise_after_episodes=1), None, "p01"
    )
    assert [every.due(0.0, n) for n in (0, 1, 1, 2, 3)] == [False, True, False, True, True]
    timed = OnlinePersonalisation.for_study(None, StudyConfig(personalise_every_min=3), None, "p01")
    assert timed.min_episodes == MIN_EPISODES and not timed.due(10.0, 5)  # episodes do not drive it
    prior = PersonaliseConfig(method="prior", prior_half_life=2)
    chosen = StudyConfig(personalise_after_episodes=1, personalise=prior)
    assert OnlinePersonalisation.for_study(None, chosen, None, "p01").config == prior
    with pytest.raises(ValueError, match="needs one schedule"):
        OnlinePersonalisation(None, 60.0, prior, "p01", after_episodes=1)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        (
            {"personalise_after_episodes": -1},
            "personalise after episodes must be 0 \\(off\\) or positive, got -1",
        ),
        ({"personalise_after_episodes": 1.5}, "personalise after episodes must be a whole number, got 1.5"),
        ({"personalise_after_episodes": 2, "personalise_every_min": 5}, "not both"),
    ],
)
def test_study_config_refuses_bad_personalisation_schedules(fields, message):
    with pytest.raises(ValueError, match=message):
        StudyConfig(**fields)


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (
            ["--personalise-variant", "method=prior"],
            "needs --personalise-every or --personalise-after-episodes",
        ),
        (
            ["--personalise-after-episodes", "1", "--personalise-variant", "colour=3"],
            "unknown setting 'colour'",
        ),
        (
            ["--personalise-after-episodes", "1", "--personalise-variant", "method=magic"],
            "unknown personalisation",
        ),
        (
            ["--personalise-after-episodes", "1", "--personalise-variant", "every=1"],
            "unknown setting 'every'",
        ),
        (["--personalise-after-episodes", "-2"], "must be 0 \\(off\\) or positive, got -2"),
        (["--personalise-after-episodes", "1", "--personalise-every", "3"], "not both"),
    ],
)
def test_simstudy_refuses_bad_personalisation_options_in_one_line(bundle_dir, extra, message):
    with pytest.raises(SystemExit, match=f"^handover-console simstudy: error: [^\\n]*{message}[^\\n]*$"):
        main(
            [
                "simstudy",
                "--participants",
                "1",
                "--minutes",
                "1",
                "--model",
                str(bundle_dir),
                "--quiet",
                *extra,
            ]
        )


def test_wrong_side_and_bad_by_fifth_from_hand_counted_episode_logs(tmp_path, capsys):
    """Each participant's episodes split into fifths by rank (personalise-eval's rule), then pooled."""
    from server.studies.report import by_fifth

    def log(wrong: list[int], bad: list[int], n: int) -> list[dict]:
        return [{"episode": 10 + e, "wrong_side": e in wrong, "bad": e in bad} for e in range(n)]

    # participant A: 10 episodes, 2 per fifth; B: 5 episodes, 1 per fifth
    fifths = by_fifth([log(wrong=[0, 9], bad=[0, 4, 9], n=10), log(wrong=[4], bad=[2, 4], n=5)])
    assert fifths["episodes"] == [3, 3, 3, 3, 3]
    assert fifths["wrong_side_pct"] == pytest.approx([100 / 3, 0, 0, 0, 200 / 3])
    assert fifths["bad_pct"] == pytest.approx([100 / 3, 0, 200 / 3, 0, 200 / 3])
    assert fifths["wrong_side_pct_last_three"] == pytest.approx(200 / 9)
    assert fifths["bad_pct_last_three"] == pytest.approx(400 / 9)
    assert by_fifth([[], []]) is None
    # a run written before the summary had the fifths: simstudy-table takes them from the sessions
    run = {"label": "old", "summary": summary_row([]), "sessions": [{"episode_log": log([0], [0], 5)}]}
    del run["summary"]["by_fifth"]
    (tmp_path / "old.json").write_text(json.dumps(run))
    assert main(["simstudy-table", str(tmp_path / "old.json")]) == 0
    assert "| old | 100.0 / 0.0 / 0.0 / 0.0 / 0.0 | 0.0 |" in capsys.readouterr().out

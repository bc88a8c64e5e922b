"""Online personalisation evaluation (adapt before every episode) and the prior recalibration's options."""

from __future__ import annotations

import numpy as np
import pytest

from policy.decision_log import logs_from_sessions
from policy.fact_csv_write import write_fact_csv
from policy.fact_schema import Otp
from policy.personalise import AdaptationSet, PersonaliseConfig, adaptation_set, prior_shift, recency_weights
from policy.personalise_eval import Schedule, evaluate_personalisation, schedule_from_text
from policy.train import TrainPreset
from server.cli import main
from tests.policy.fake_sessions import make_session

TINY = TrainPreset("tiny", learning_rate=3e-3, batch_size=256, max_epochs=2, patience=1)


def _set(y, label_w=None, rank=None) -> AdaptationSet:
    y = np.asarray(y, np.int64)
    label_w = np.ones(len(y)) if label_w is None else np.asarray(label_w, np.float64)
    rank = np.zeros(len(y)) if rank is None else np.asarray(rank, np.float64)
    episodes = len(np.unique(rank))
    return AdaptationSet(np.zeros((len(y), 5, 100), np.float32), y, label_w, episodes, rank, label_w)


def test_prior_shift_is_log_q_over_p_on_known_inputs():
    data = _set([0, 0, 0, 1])  # q = (0.75, 0.25, 0)
    probs = np.tile([0.5, 0.25, 0.25], (4, 1))  # p = (0.5, 0.25, 0.25)
    config = PersonaliseConfig(method="prior", prior_smoothing=1e-12, recency_half_life=0)
    shift = prior_shift(probs, data, config)
    p = (np.array([2.0, 1.0, 1.0]) + 1e-6) / (4 + 3e-6)  # the weighted sum of probabilities, + 1e-6 per class
    q = (np.array([3.0, 1.0, 0.0]) + 1e-12) / (4 + 3e-12)
    assert np.allclose(shift, np.log(q / p), rtol=0, atol=1e-12)
    assert shift[0] == pytest.approx(np.log(1.5), abs=1e-5) and shift[1] == pytest.approx(0.0, abs=1e-5)


def test_pseudo_episodes_shrink_q_toward_the_model():
    data = _set([0] * 10 + [1] * 10, rank=[0] * 10 + [1] * 10)  # 2 episodes of 10 samples: q = (0.5, 0.5, 0)
    probs = np.tile([0.2, 0.7, 0.1], (20, 1))
    exact = PersonaliseConfig(method="prior", prior_smoothing=1e-12, recency_half_life=0)
    shrunk = PersonaliseConfig(
        method="prior", prior_smoothing=0.0, recency_half_life=0, prior_pseudo_episodes=2.0
    )
    p = (np.array([4.0, 14.0, 2.0]) + 1e-6) / (20 + 3e-6)
    # 2 pseudo-episodes of 10 samples spread as p beside the 20 real samples
    q = (np.array([10.0, 10.0, 0.0]) + 20.0 * p) / 40.0
    assert np.allclose(prior_shift(probs, data, shrunk), np.log(q / p), rtol=0, atol=1e-12)
    # the shrunk shift lies between 0 and the exact one for the seen classes; no data weight -> no shift
    assert np.all(np.abs(prior_shift(probs, data, shrunk)[:2]) < np.abs(prior_shift(probs, data, exact)[:2]))
    huge = PersonaliseConfig(method="prior", prior_smoothing=0.0, prior_pseudo_episodes=1e9)
    assert np.allclose(prior_shift(probs, data, huge), 0.0, atol=1e-7)


def test_prior_half_life_weighs_q_by_its_own_recency():
    data = _set([0, 1, 1], rank=[0, 1, 2])
    assert np.array_equal(data.weights(1.0), recency_weights(np.array([0.0, 1.0, 2.0]), 1.0))
    probs = np.tile([1 / 3, 1 / 3, 1 / 3], (3, 1))
    config = PersonaliseConfig(
        method="prior", prior_smoothing=1e-12, recency_half_life=0, prior_half_life=1.0
    )
    assert config.prior_recency == 1.0
    w = np.array([0.25, 0.5, 1.0])
    q = (np.array([0.25, 1.5, 0.0]) + 1e-12) / (w.sum() + 3e-12)
    shift = prior_shift(probs, data, config)
    assert np.allclose(shift[:2], np.log(q[:2] * 3), atol=1e-12)


def test_cutting_the_whole_set_before_an_episode_equals_building_it_there():
    log = logs_from_sessions([make_session("p1_x", 6, seed=3)])[0]
    config = PersonaliseConfig(recency_half_life=2.0)
    whole = adaptation_set([log], "otp", [None], config)
    for e in (1, 4, 6):
        built, cut = adaptation_set([log], "otp", [e], config), whole.before(e, config.recency_half_life)
        assert np.array_equal(built.x, cut.x) and np.array_equal(built.y, cut.y)
        assert np.array_equal(built.w, cut.w) and built.episodes == cut.episodes == e


def _alternating(name: str, seed: int):
    """Ten episodes whose OTP alternates, so the previous episode's label is always the wrong one."""
    return make_session(name, 10, seed=seed, otps=[Otp.MIDDLE, Otp.LEFT] * 5)


def test_online_episode_is_never_scored_by_a_model_that_saw_it():
    logs = logs_from_sessions([_alternating(f"p{i}_x", i) for i in range(2)])
    # The prior alone with a tiny half-life: the model predicts the last adapted episode's OTP with certainty.
    # Adapted on earlier episodes only it is wrong on every alternating episode after the first; had it seen the
    # episode it scores, it would be right.
    last_only = PersonaliseConfig(method="prior", prior_half_life=0.01, prior_smoothing=1e-12, threads=1)
    both = PersonaliseConfig(method="both", max_epochs=1, max_seconds=30.0, threads=1)
    result = evaluate_personalisation(
        logs,
        TINY,
        {"last": Schedule(last_only, every_episodes=1), "both": Schedule(both, every_episodes=3)},
        folds=2,
        progress=False,
        threads=1,
    )
    for label in ("last", "both"):
        assert len(result.trace[label]) == 2 * 10
        assert all(seen < scored for _, scored, seen in result.trace[label])
        assert [seen for name, _, seen in result.trace[label] if name == "p0_x"] == list(range(-1, 9))
    scores = result.personalised["last"]
    assert scores.correct[1:] == [0, 0, 0, 0]  # fifths 2-5: never the episode's own label
    assert scores.correct[0] < scores.total[0]  # fifth 1 = episodes 0 and 1; episode 1 is wrong too
    assert result.previous.correct[1:] == [0, 0, 0, 0]  # the no-model row says the same
    assert result.oracle.percent == [50.0] * 5  # each fifth: one MIDDLE and one LEFT episode
    # fine-tunes only every 3rd episode; a prior update before every episode with earlier data
    assert len(result.finetune_seconds["both"]) == 2 * 3 and len(result.adapt_seconds["both"]) == 2 * 9


def test_schedule_from_text_and_its_errors():
    schedule = schedule_from_text("method=prior,prior_half_life=2,every=1,max_epochs=5")
    assert schedule.online and schedule.every_episodes == 1
    assert schedule.config.method == "prior" and schedule.config.prior_half_life == 2.0
    assert schedule.config.max_epochs == 5 and isinstance(schedule.config.max_epochs, int)
    assert not schedule_from_text("method=both,every=fifth").online
    for text, message in (
        ("every=0", "every must be a number of episodes"),
        ("colour=3", "unknown setting 'colour'"),
        ("max_epochs=lots", "max_epochs must be a number"),
        ("every", "is not KEY=VALUE"),
        ("method=magic", "unknown personalisation method"),
        ("prior_pseudo_episodes=-1", "prior_pseudo_episodes must be >= 0"),
    ):
        with pytest.raises(ValueError, match=message):
            schedule_from_text(text)


def test_config_from_text_is_the_variant_parser_without_the_schedule():
    """`simstudy --personalise-variant` and `personalise-eval --variant` read settings with one parser."""
    from policy.personalise import PersonaliseConfig, config_from_text

    base = PersonaliseConfig(threads=1, max_seconds=10.0)
    config, rest = config_from_text("method=prior, prior_half_life=2", base)
    assert config == PersonaliseConfig(method="prior", prior_half_life=2.0, threads=1, max_seconds=10.0)
    assert rest == {}
    config, rest = config_from_text("prior_half_life=none,every=3,max_seconds=inf", base, extra=("every",))
    assert config.prior_half_life is None and config.max_seconds == float("inf") and rest == {"every": "3"}
    with pytest.raises(ValueError, match="unknown setting 'every'; expected one of method, "):
        config_from_text("every=3", base)
    assert schedule_from_text("every=3,method=prior").config == config_from_text("method=prior")[0]


def test_personalise_eval_cli_refuses_bad_online_settings_in_one_line(tmp_path):
    write_fact_csv(_alternating("p1_x", 0), tmp_path / "p1_x.csv")
    with pytest.raises(
        SystemExit, match="^handover-console personalise-eval: error: every episodes must be 1"
    ):
        main(["personalise-eval", str(tmp_path), "--schedule", "online", "--every-episodes", "0", "--quiet"])
    with pytest.raises(SystemExit, match="^handover-console personalise-eval: error: variant 'colour=3'"):
        main(["personalise-eval", str(tmp_path), "--variant", "colour=3", "--quiet"])


def test_replot_draws_a_saved_run_and_refuses_what_is_not_one(tmp_path, capsys):
    import json

    from PIL import Image

    percent = {
        "generic": [90.0, 80.0, 70.0, 75.0, 80.0],
        "personalised (method=prior,every=1,prior_half_life=2)": [90.0, 82.0, 79.0, 83.0, 84.0],
        "oracle_fifth_majority": [95.0] * 5,
        "paper_generic": [92.2, 81.6, 71.6, 71.4, 76.5],
    }
    saved = tmp_path / "run.json"
    saved.write_text(json.dumps({"otp_accuracy_by_fifth_pct": percent}))
    main(["personalise-eval", "--replot", str(saved), "--plot", str(tmp_path / "p.png")])
    with Image.open(tmp_path / "p.png") as image:  # chart + a legend line per series drawn (3)
        assert image.size[0] == 720 and image.size[1] > 400
    (tmp_path / "bad.json").write_text("{}")
    with pytest.raises(SystemExit, match="^handover-console personalise-eval: error: --replot .*bad.json"):
        main(["personalise-eval", "--replot", str(tmp_path / "bad.json"), "--plot", str(tmp_path / "q.png")])
    with pytest.raises(SystemExit, match="^handover-console personalise-eval: error: DATA: give"):
        main(["personalise-eval", "--quiet"])

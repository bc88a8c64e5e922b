"""bench/bench_error_location.py: where a window sits relative to the "go" span, the cue and the
distractors (the core of the error-location table in docs/POLICY.md)."""

import importlib
import json
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"


@pytest.fixture
def bench(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCH))
    return importlib.import_module("bench_error_location")


def names(bench, codes):
    return [bench.LOCATIONS[c] for c in codes]


def test_go_runs_are_the_consecutive_spans(bench):
    assert bench.go_runs(np.array([3, 4, 5, 10, 11])).tolist() == [[3, 6], [10, 12]]
    assert bench.go_runs(np.array([7])).tolist() == [[7, 8]]
    assert bench.go_runs(np.array([], np.int64)).shape == (0, 2)


def test_locate_bands_onsets_after_the_decision_and_distractors(bench):
    runs = np.array([[100, 150]])  # go rows 100..149, the decision at row 150
    onsets = np.array([[110, 130]])  # prep onset, cue onset
    distractors = np.array([[300, 320]])
    rows = [100, 104, 105, 109, 110, 129, 130, 144, 145, 149, 95, 99, 94, 150, 154, 155, 199, 200, 300, 323]
    rows += [324, 296]
    expected = (
        ["go, first 0.5 s"] * 2
        + ["go, before the prep onset"] * 2
        + ["go, prep to cue onset"] * 2
        + ["go, from the cue onset"] * 2
        + ["go, last 0.5 s"] * 2
        + ["wait, 0.5 s before go"] * 2
        + ["wait, elsewhere"]
        + ["wait, 0.5 s after the decision"] * 2
        + ["wait, 0.5-5 s after the decision"] * 2
        + ["wait, elsewhere"]
        + ["wait, during a distractor"] * 2  # row 323's window (319-323) still holds row 319
        + ["wait, elsewhere"] * 2  # row 296's window (292-296) ends before the distractor
    )
    assert names(bench, bench.locate(np.array(rows), runs, onsets, distractors)) == expected


def test_onsets_outside_the_run_unknown_onsets_and_bands_over_distractors(bench):
    runs = np.array([[100, 150]])
    late_cue = np.array([[90, 170]])  # the robot went before the participant cued
    assert (
        names(bench, bench.locate(np.array([120, 140]), runs, late_cue, np.zeros((0, 2))))
        == ["go, prep to cue onset"] * 2
    )
    unknown = np.array([[bench.UNKNOWN, bench.UNKNOWN]])
    distractors = np.array([[150, 160], [120, 125]])
    got = names(bench, bench.locate(np.array([152, 158, 121]), runs, unknown, distractors))
    assert got == [
        "wait, 0.5 s after the decision",
        "wait, 0.5-5 s after the decision",
        "go, from the cue onset",
    ]
    assert names(
        bench, bench.locate(np.array([5]), np.zeros((0, 2)), np.zeros((0, 2)), np.zeros((0, 2)))
    ) == ["wait, elsewhere"]


def test_truth_of_matches_runs_to_episodes_by_the_decision(bench, tmp_path):
    csv = tmp_path / "p01_sim.csv"
    episodes = [
        {"start": {"action": 15.0, "prep_onset": 8.0, "cue_onset": 13.04}, "transfer": {"cue_onset": 20.0}},
        {"start": {"action": 45.1, "prep_onset": None, "cue_onset": 47.0}},  # cue after the decision
        {"start": {"action": None, "cue_onset": 80.0}},  # aborted: no decision
    ]
    distractors = [{"start": 30.05, "duration": 1.0}, {"start": 50.0, "duration": 0.34}]
    profile = {"idiosyncratic_cue": "drink", "cue_strength": 0.6, "jitter": 0.01}
    truth = {"episodes": episodes, "distractors": distractors, "profile": profile}
    csv.with_suffix(".truth.json").write_text(json.dumps(truth))
    runs = np.array([[100, 150], [401, 451], [850, 900]])
    onsets, spans = bench.truth_of(csv, "episode_start", runs)
    u = bench.UNKNOWN
    assert onsets.tolist() == [[80, 131], [u, 470], [u, u]]  # 13.04 s -> row 131; run 3 has no episode
    assert spans.tolist() == [[300, 311], [500, 504]]
    assert bench.profile_of(csv) == {"idiosyncratic_cue": "drink", "cue_strength": 0.6} | {
        k: None for k in ("cue_lead_s", "distractor_rate_per_min", "body_scale")
    }
    assert bench.profile_of(tmp_path / "p02_sim.csv") == {}
    onsets, spans = bench.truth_of(tmp_path / "p02_sim.csv", "episode_start", runs)  # no sidecar
    assert (onsets == u).all() and spans.shape == (0, 2)


def test_locations_and_before_prep_per_sample(bench):
    from policy.labels import SampleSet

    truth = [
        (np.array([[100, 150]]), np.array([[120, 140]]), np.zeros((0, 2))),
        (np.array([[10, 60]]), np.array([[70, 70]]), np.zeros((0, 2))),  # prep after the decision
    ]
    rows = np.array([104, 110, 125, 30, 70, 8])
    samples = SampleSet(
        np.array([0, 0, 0, 1, 1, 1], np.int32), rows.astype(np.int32), np.zeros(6, np.int8), np.zeros(6)
    )
    assert names(bench, bench.locations_of(samples, truth)) == [
        "go, first 0.5 s",
        "go, before the prep onset",
        "go, prep to cue onset",
        "go, before the prep onset",
        "wait, 0.5-5 s after the decision",
        "wait, 0.5 s before go",
    ]
    # row 104 is in the first 0.5 s band and before the prep onset too: left out with the others
    assert bench.before_prep(samples, truth).tolist() == [True, True, False, True, False, False]


def test_location_table_shares_and_rates(bench):
    where = np.array([0, 0, 1, 9, 9, 9])
    wrong = np.array([True, False, True, True, False, False])
    table = {r["location"]: r for r in bench.location_table(where, wrong)}
    assert [r["location"] for r in bench.location_table(where, wrong)] == list(bench.LOCATIONS)
    assert table["go, first 0.5 s"] == {
        "location": "go, first 0.5 s",
        "windows": 2,
        "errors": 1,
        "share_of_errors_pct": pytest.approx(100 / 3, abs=0.05),
        "error_rate_pct": 50.0,
    }
    assert table["wait, elsewhere"]["error_rate_pct"] == pytest.approx(100 / 3, abs=0.05)
    assert sum(r["errors"] for r in table.values()) == 3
    assert table["wait, during a distractor"]["windows"] == 0

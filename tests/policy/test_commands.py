"""`handover-console train` and `cv` on small FACT files written to a temporary folder."""

from __future__ import annotations

import json

import pytest

from policy.bundle import load_bundle
from policy.fact_csv import write_fact_csv
from policy.runner import PolicyRunner
from server.cli import main
from tests.policy.fake_sessions import make_sessions


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fact")
    for session in make_sessions(5, episodes=3):
        write_fact_csv(session, folder / f"{session.name}.csv")
    return folder


@pytest.mark.slow
def test_train_writes_a_bundle_the_runner_can_use(data_dir, tmp_path, capsys):
    cv_json = tmp_path / "cv.json"
    cv_json.write_text(json.dumps({"otp": {"participant": {"mean_accuracy": 0.9}}}))
    out = tmp_path / "model"
    args = [
        "train",
        str(data_dir),
        "--out",
        str(out),
        "--seed",
        "3",
        "--quiet",
        "--threads",
        "1",
        "--cv-json",
        str(cv_json),
    ]
    assert main(args) == 0
    bundle = load_bundle(out)
    assert bundle.version in capsys.readouterr().out
    m = bundle.manifest
    assert m.preset["name"] == "fast" and m.seed == 3
    assert m.training_data["sessions"] == ["p1", "p2", "p3", "p4", "p5"]
    assert m.cv_metrics["otp"]["participant"]["mean_accuracy"] == 0.9
    assert m.command.startswith("handover-console ") and m.classifiers["otp"].training_samples > 0
    runner = PolicyRunner(bundle)
    frame = [[0.0, 0.0, 0.0, 0.9]] * 25
    for i in range(5):
        step = runner.push(frame, 0.1 * i, "START_TRANSFER")
    assert step.ready and step.otp in ("LEFT", "MIDDLE", "RIGHT")
    with pytest.raises(SystemExit, match="already exists"):
        main(args)
    # train records the recommended proposal floor on the same sessions and leaves no scratch bundle
    assert m.proposal_floor["rule"] == "go-onsets-v1" and m.parent_version is None
    assert set(m.proposal_floor["classifiers"]) == {"episode_start", "transfer_start", "transfer_complete"}
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cv.json", "model"]
    # proposal-floor: the same weights, a new version whose parent is the old one
    again = tmp_path / "again"
    assert main(["proposal-floor", str(out), str(data_dir), "--out", str(again), "--quiet"]) == 0
    new = load_bundle(again)
    assert new.version != bundle.version and new.manifest.parent_version == bundle.version
    assert new.manifest.weights_digest == m.weights_digest
    assert new.manifest.proposal_floor["classifiers"] == m.proposal_floor["classifiers"]


def test_cv_writes_json_and_markdown_in_the_papers_shape(data_dir, tmp_path, capsys):
    json_path, md_path = tmp_path / "cv.json", tmp_path / "cv.md"
    args = [
        "cv",
        str(data_dir),
        "--by",
        "participant",
        "--classifier",
        "otp",
        "--classifier",
        "episode_start",
        "--fold",
        "1",
        "--baseline",
        "--quiet",
        "--threads",
        "1",
        "--json",
        str(json_path),
        "--report",
        str(md_path),
    ]
    assert main(args) == 0
    report = json.loads(json_path.read_text())
    assert report["preset"] == "fast" and len(report["data_fingerprint"]) == 32
    for classifier in ("otp", "episode_start"):
        entry = report[classifier]["participant"]
        assert 0.0 <= entry["mean_accuracy"] <= 1.0 and len(entry["fold_accuracies"]) == 1
        assert entry["folds"] == [0] and "baseline" in entry
    assert len(report["otp_by_episode_fifth"]["participant"]) == 5
    assert report["paper"]["otp_by_episode_fifth_percent"] == [92.2, 81.6, 71.6, 71.4, 76.5]
    markdown = md_path.read_text()
    assert "| `otp` |" in markdown and "74.1" in markdown and "n-th 20 %" in markdown
    assert "Mean accuracy" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["cv", "/nonexistent/x.csv"], "no such file or directory"),
        (["cv", "{data}", "--classifier", "dance"], "unknown classifier 'dance'"),
        (["cv", "{data}", "--fold", "6"], "--fold must be 1-5"),
    ],
)
def test_user_errors_are_one_clear_line(data_dir, args, message):
    args = [a.replace("{data}", str(data_dir)) for a in args]
    with pytest.raises(SystemExit) as info:
        main(args + ["--quiet"])
    assert str(info.value).startswith("handover-console cv: error:") and message in str(info.value)

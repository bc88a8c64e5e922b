"""`cv-compare`: one preset against another, paired fold by fold, from `cv --json` reports."""

from __future__ import annotations

import json

import pytest

from policy.report_compare import CompareError, compare_markdown
from server.cli import main


def _report(
    preset: str, scheme: str, accuracies: dict[str, list[float]], folds=(0, 1, 2, 3, 4), **extra
) -> dict:
    report = {
        "preset": preset,
        "seed": 0,
        "otp_oversampling": True,
        "data_fingerprint": "abc",
        "seconds": {scheme: 100.0},
    }
    for classifier, values in accuracies.items():
        report[classifier] = {
            scheme: {
                "mean_accuracy": sum(values) / len(values),
                "fold_accuracies": values,
                "folds": list(folds),
                "fold_epochs": [10] * len(values),
            }
        }
    report.update(extra)
    return report


def _row(table: str, classifier: str, scheme: str) -> list[str]:
    for line in table.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if cells[0] == f"`{classifier}`" and cells[1].startswith(scheme):
            return cells
    raise AssertionError(f"no row for {classifier} / {scheme} in\n{table}")


def test_differences_are_paired_per_fold_and_both_schemes_merge():
    paper = [
        _report("paper", "participant", {"otp": [0.70, 0.80, 0.90, 0.60, 0.75]}),
        _report("paper", "episode", {"otp": [0.80] * 5}),
    ]
    fast = [_report("fast", "participant", {"otp": [0.72, 0.78, 0.90, 0.65, 0.75]})]
    table = compare_markdown(paper + fast, reference="paper")
    row = _row(table, "otp", "participant")
    assert row[2:6] == ["75.0", "76.0", "+1.0", "-2.0 / +5.0"]
    with pytest.raises(AssertionError):
        _row(table, "otp", "episode")  # no `fast` episode CV to compare with


def test_only_folds_both_presets_ran_are_compared():
    paper = _report("paper", "participant", {"episode_start": [0.90]}, folds=(0,))
    fast = _report("fast", "participant", {"episode_start": [0.80, 0.99, 0.99, 0.99, 0.99]})
    row = _row(compare_markdown([paper, fast], "paper"), "episode_start", "participant")
    assert row[1] == "participant (fold 1)" and row[2:5] == ["90.0", "80.0", "-10.0"]


def test_an_ablation_is_kept_apart_from_the_published_recipe():
    paper = _report("paper", "participant", {"otp": [0.7] * 5})
    fast = _report("fast", "participant", {"otp": [0.7] * 5})
    ablation = _report("fast", "participant", {"otp": [0.8] * 5}, otp_oversampling=False)
    table = compare_markdown([paper, fast, ablation], "paper")
    assert "`fast-no-otp-oversampling` - `paper`" in table
    row = _row(table, "otp", "participant")
    assert row[3:5] == ["70.0", "+0.0"] and row[6:8] == ["80.0", "+10.0"]


@pytest.mark.parametrize(
    "reports, reference, message",
    [
        (
            [_report("fast", "participant", {"otp": [0.7] * 5})],
            "paper",
            "no report for the reference preset 'paper'",
        ),
        ([_report("paper", "participant", {"otp": [0.7] * 5})], "paper", "at least one other preset"),
        (
            [
                _report("paper", "participant", {"otp": [0.7] * 5}),
                _report("fast", "participant", {"otp": [0.7] * 5}, data_fingerprint="xyz"),
            ],
            "paper",
            "different data",
        ),
        (
            [
                _report("paper", "participant", {"otp": [0.7] * 5}),
                _report("fast", "participant", {"otp": [0.7] * 5}, seed=1),
            ],
            "paper",
            "different seeds",
        ),
        ([{"otp": {}}], "paper", "not a `cv --json` report"),
    ],
)
def test_unusable_inputs_are_refused_with_the_reason(reports, reference, message):
    with pytest.raises(CompareError, match=message):
        compare_markdown(reports, reference)


def test_command_writes_the_table_and_names_a_bad_file(tmp_path, capsys):
    paper, fast = tmp_path / "paper.json", tmp_path / "fast.json"
    paper.write_text(json.dumps(_report("paper", "episode", {"transfer_start": [0.99] * 5})))
    fast.write_text(json.dumps(_report("fast", "episode", {"transfer_start": [0.98] * 5})))
    out = tmp_path / "compare.md"
    assert main(["cv-compare", str(fast), str(paper), "--out", str(out)]) == 0
    assert "| `transfer_start` | episode | 99.0 | 98.0 | -1.0 |" in out.read_text()
    assert out.read_text() in capsys.readouterr().out
    broken = tmp_path / "broken.json"
    broken.write_text("{not json")
    with pytest.raises(SystemExit, match="broken.json"):
        main(["cv-compare", str(broken), str(paper)])


def test_committed_cv_reports_reproduce_the_documented_comparison():
    """docs/cv holds the CV reports behind docs/POLICY.md; the fast-vs-paper table there is cv-compare's output."""
    from pathlib import Path

    docs = Path(__file__).resolve().parents[2] / "docs"
    names = ["paper_participant", "paper_episode", "fast_participant", "fast_episode"]
    reports = [json.loads((docs / "cv" / f"{name}.json").read_text()) for name in names]
    table = compare_markdown(reports, "paper")
    assert table == (docs / "cv" / "fast_vs_paper.md").read_text()
    policy = (docs / "POLICY.md").read_text()
    rows = [line for line in table.splitlines() if line.startswith("| `")]
    assert len(rows) == 8 and all(row in policy for row in rows)

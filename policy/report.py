"""CV reports in the shape of the paper's tables, as Markdown and JSON."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from policy.comparison import MODELS
from policy.cv import CvResult
from policy.folds import Scheme
from policy.labels import CLASSIFIERS

# Published mean accuracies (%), (episode CV, participant CV).
PAPER_ACCURACY: dict[str, tuple[float, float]] = {
    "episode_start": (98.8, 98.2),
    "transfer_start": (99.0, 98.2),
    "transfer_complete": (98.9, 98.4),
    "otp": (78.6, 74.1),
}
# Published OTP accuracy (%) on the n-th 20 % of each participant's episodes.
PAPER_OTP_BY_FIFTH: tuple[float, ...] = (92.2, 81.6, 71.6, 71.4, 76.5)
SCHEME_ORDER = (Scheme.EPISODE, Scheme.PARTICIPANT)  # the paper's column order


def _pct(value: float | None) -> str:
    return "-" if value is None or value != value else f"{100 * value:.1f}"


def report_json(results: Sequence[CvResult]) -> dict:
    """{classifier: {scheme: {mean_accuracy, fold_accuracies, ...}}, otp_by_episode_fifth: {scheme: [...]}, ...}."""
    if not results:
        raise ValueError("no CV results to report")
    first = results[0]
    out: dict = {
        "preset": first.preset.name,
        "preset_settings": first.preset.as_dict(),
        "seed": first.seed,
        "otp_oversampling": first.otp_oversampling,
        "features": first.recipe.as_dict(),
        "data_fingerprint": first.data_fingerprint,
        "sessions": first.sessions,
    }
    for classifier in CLASSIFIERS:
        per_scheme = {}
        for r in results:
            s = r.scores.get(classifier)
            if s is None or not s.folds:  # not asked for, or (partial report) no fold finished yet
                continue
            entry = {
                "mean_accuracy": s.mean_accuracy,
                "fold_accuracies": s.fold_accuracies,
                "folds": s.folds,
                "fold_test_sizes": s.fold_test_sizes,
                "fold_epochs": s.fold_epochs,
                "fold_train_seconds": s.fold_seconds,
            }
            if s.baseline_fold_accuracies:
                entry["baseline"] = {
                    "name": "logistic regression",
                    "mean_accuracy": s.baseline_mean_accuracy,
                    "fold_accuracies": s.baseline_fold_accuracies,
                }
            if s.model_fold_accuracies:
                entry["models"] = {
                    name: {"mean_accuracy": float(np.mean(values)), "fold_accuracies": values}
                    for name, values in s.model_fold_accuracies.items()
                }
            per_scheme[r.scheme.value] = entry
        if per_scheme:
            out[classifier] = per_scheme
    out["otp_by_episode_fifth"] = {
        r.scheme.value: r.otp_by_episode_fifth for r in results if "otp" in r.scores
    }
    out["seconds"] = {r.scheme.value: r.seconds for r in results}
    out["paper"] = {
        "accuracy_percent": {c: {"episode": e, "participant": p} for c, (e, p) in PAPER_ACCURACY.items()},
        "otp_by_episode_fifth_percent": list(PAPER_OTP_BY_FIFTH),
    }
    return out


def merge_reports(reports: Sequence[dict]) -> dict:
    """One report from several `report_json` outputs of the same data and preset (e.g. one per scheme)."""
    if not reports:
        raise ValueError("no CV reports to merge")
    merged = json.loads(json.dumps(reports[0]))
    for other in reports[1:]:
        if other.get("data_fingerprint") != merged.get("data_fingerprint") or other.get(
            "preset"
        ) != merged.get("preset"):
            raise ValueError("CV reports disagree on data fingerprint or preset; they cannot be merged")
        for key in CLASSIFIERS + ("otp_by_episode_fifth", "seconds"):
            merged.setdefault(key, {}).update(other.get(key, {}))
    return merged


def report_markdown(results: Sequence[CvResult], command: str | None = None) -> str:
    by_scheme = {r.scheme: r for r in results}
    schemes = [s for s in SCHEME_ORDER if s in by_scheme]
    first = results[0]
    lines = [
        f"### Cross-validation, preset `{first.preset.name}`",
        "",
        f"Data: {len(first.sessions)} sessions, fingerprint `{first.data_fingerprint}`, seed {first.seed}; "
        f"feature rule `{first.recipe.rule}`, training augmentation {'on' if first.recipe.augment else 'off'}, "
        f"OTP training over-sampling `{first.recipe.otp_oversampling}`"
        f"{' (published)' if first.otp_oversampling else ''}.",
    ]
    if command:
        lines += ["", f"Command: `{command}`"]
    has_baseline = any(s.baseline_fold_accuracies for r in results for s in r.scores.values())
    others = [
        m for m in MODELS if any(m in s.model_fold_accuracies for r in results for s in r.scores.values())
    ]
    header = ["classifier"] + [f"CNN, {s.value} CV" for s in schemes]
    if has_baseline:
        header += [f"logistic, {s.value} CV" for s in schemes]
    header += [f"{m}, {s.value} CV" for m in others for s in schemes]
    header += [f"paper, {s.value} CV" for s in schemes]
    lines += [
        "",
        "Mean accuracy (%) over the folds:",
        "",
        "| " + " | ".join(header) + " |",
        "|" + "---|" * len(header),
    ]
    for classifier in CLASSIFIERS:
        if not any(classifier in by_scheme[s].scores for s in schemes):
            continue
        row = [f"`{classifier}`"]
        row += [
            _pct(by_scheme[s].scores[classifier].mean_accuracy) if classifier in by_scheme[s].scores else "-"
            for s in schemes
        ]
        if has_baseline:
            row += [
                _pct(by_scheme[s].scores[classifier].baseline_mean_accuracy)
                if classifier in by_scheme[s].scores
                else "-"
                for s in schemes
            ]
        for m in others:
            for s in schemes:
                values = (
                    by_scheme[s].scores[classifier].model_fold_accuracies.get(m)
                    if classifier in by_scheme[s].scores
                    else None
                )
                row.append(_pct(float(np.mean(values))) if values else "-")
        paper = PAPER_ACCURACY[classifier]
        row += [f"{paper[0] if s is Scheme.EPISODE else paper[1]:.1f}" for s in schemes]
        lines.append("| " + " | ".join(row) + " |")
    otp_runs = [by_scheme[s] for s in schemes if "otp" in by_scheme[s].scores]
    if otp_runs:
        lines += ["", "OTP accuracy (%) on the n-th 20 % of each participant's episodes:", ""]
        lines += ["| | 1st | 2nd | 3rd | 4th | 5th |", "|---|---|---|---|---|---|"]
        lines.append("| paper (episode CV) | " + " | ".join(f"{v:.1f}" for v in PAPER_OTP_BY_FIFTH) + " |")
        for r in otp_runs:
            lines.append(
                f"| CNN, {r.scheme.value} CV | " + " | ".join(_pct(v) for v in r.otp_by_episode_fifth) + " |"
            )
    lines += ["", "Per-fold accuracy (%) of the CNN:", ""]
    for s in schemes:
        r = by_scheme[s]
        for classifier, score in r.scores.items():
            if not score.folds:
                continue
            folds = ", ".join(f"{f + 1}: {_pct(a)}" for f, a in zip(score.folds, score.fold_accuracies))
            lines.append(f"- {s.value} CV, `{classifier}`: {folds}")
    lines += [
        "",
        "Wall time: " + ", ".join(f"{s.value} CV {by_scheme[s].seconds:.0f} s" for s in schemes) + ".",
    ]
    return "\n".join(lines) + "\n"


def write_reports(
    results: Sequence[CvResult],
    json_path: Path | None,
    markdown_path: Path | None,
    command: str | None,
    partial: str | None = None,
) -> None:
    """Write the reports; `partial` (e.g. "3 of 20 fits done") marks a report of an unfinished run."""
    if json_path is not None:
        report = report_json(results)
        if partial is not None:
            report["partial"] = partial
        _replace(Path(json_path), json.dumps(report, indent=2) + "\n")
    if markdown_path is not None:
        text = report_markdown(results, command)
        if partial is not None:
            text = f"**Partial report of an unfinished run: {partial}.**\n\n" + text
        _replace(Path(markdown_path), text)


def _replace(path: Path, text: str) -> None:
    """Write via a temporary file and rename, so a reader never sees half a report."""
    scratch = path.with_name(path.name + ".tmp")
    scratch.write_text(text)
    scratch.replace(path)

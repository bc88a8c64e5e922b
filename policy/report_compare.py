"""How close one preset's CV accuracy is to another's: a Markdown table from `cv --json` reports.

Used to answer "how close is `fast` to `paper`": both reports must come from the
same data (fingerprint) and seed, so the folds are the same and the comparison
is paired fold by fold.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence

from policy.labels import CLASSIFIERS
from policy.report import SCHEME_ORDER, merge_reports


class CompareError(ValueError):
    pass


def recipe_label(report: dict) -> str:
    """The preset's name, plus the recipe when it is not that preset's default (an ablation)."""
    from policy.features import recipe_for_preset

    preset = report["preset"]
    features = report.get("features")
    if features is None:  # reports from before the feature rule: only the over-sampling switch
        return preset if report.get("otp_oversampling", True) else f"{preset}-no-otp-oversampling"
    default = recipe_for_preset(preset)
    parts = [preset]
    if features.get("rule") != default.rule:
        parts.append(features.get("rule"))
    if bool(features.get("augment")) != default.augment:
        parts.append("aug" if features.get("augment") else "no-aug")
    if features.get("otp_oversampling") != default.otp_oversampling:
        parts.append(f"otp-{features.get('otp_oversampling')}")
    return "-".join(str(p) for p in parts)


def group_by_preset(reports: Sequence[dict]) -> dict[str, dict]:
    """Merge the reports of each preset (e.g. one file per scheme) into one report per preset label."""
    grouped: dict[str, list[dict]] = defaultdict(list)
    for report in reports:
        if "preset" not in report or "data_fingerprint" not in report:
            raise CompareError("not a `cv --json` report (no preset or data_fingerprint)")
        # An ablation run is its own group, never merged into the published recipe's figures.
        label = recipe_label(report)
        grouped[label].append(report)
    merged = {preset: merge_reports(group) for preset, group in grouped.items()}
    fingerprints = {r["data_fingerprint"] for r in merged.values()}
    if len(fingerprints) > 1:
        raise CompareError(
            f"the reports come from different data (fingerprints {', '.join(sorted(fingerprints))})"
        )
    seeds = {r.get("seed") for r in merged.values()}
    if len(seeds) > 1:
        raise CompareError(
            f"the reports use different seeds ({', '.join(map(str, sorted(seeds)))}); folds would not pair"
        )
    return merged


def _fold_map(entry: dict) -> dict[int, float]:
    return dict(zip(entry.get("folds", range(len(entry["fold_accuracies"]))), entry["fold_accuracies"]))


def _mean(values: Sequence[float]) -> float:
    return sum(values) / len(values)


def _baseline_note(report: dict) -> str:
    fitted = any("baseline" in entry for c in CLASSIFIERS for entry in report.get(c, {}).values())
    return " (baseline fitted too)" if fitted else ""


def compare_markdown(reports: Sequence[dict], reference: str) -> str:
    """Each other preset against `reference`: means over the folds both ran, paired per-fold differences, epochs."""
    by_preset = group_by_preset(reports)
    if reference not in by_preset:
        raise CompareError(
            f"no report for the reference preset {reference!r} (have: {', '.join(sorted(by_preset))})"
        )
    others = [p for p in sorted(by_preset) if p != reference]
    if not others:
        raise CompareError(f"only preset {reference!r} given; pass the reports of at least one other preset")
    ref = by_preset[reference]
    lines = [
        f"Accuracy (%) against preset `{reference}` on the same folds (data `{ref['data_fingerprint']}`):",
        "",
    ]
    header = ["classifier", "CV", f"`{reference}`"]
    for other in others:
        header += [f"`{other}`", f"`{other}` - `{reference}`", "per-fold difference, min / max"]
    header += [f"epochs `{p}` (mean)" for p in [reference] + others]
    lines += ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    compared = 0
    for classifier in CLASSIFIERS:
        for scheme in SCHEME_ORDER:
            ref_entry = ref.get(classifier, {}).get(scheme.value)
            if ref_entry is None:
                continue
            ref_folds = _fold_map(ref_entry)
            present = [o for o in others if scheme.value in by_preset[o].get(classifier, {})]
            common = set(ref_folds)
            for other in present:
                common &= set(_fold_map(by_preset[other][classifier][scheme.value]))
            if not present or not common:
                continue
            folds = sorted(common)
            row = [f"`{classifier}`", scheme.value, f"{100 * _mean([ref_folds[f] for f in folds]):.1f}"]
            for other in others:
                if other not in present:
                    row += ["-", "-", "-"]
                    continue
                other_folds = _fold_map(by_preset[other][classifier][scheme.value])
                diffs = [100 * (other_folds[f] - ref_folds[f]) for f in folds]
                row += [
                    f"{100 * _mean([other_folds[f] for f in folds]):.1f}",
                    f"{_mean(diffs):+.1f}",
                    f"{min(diffs):+.1f} / {max(diffs):+.1f}",
                ]
            for preset in [reference] + others:
                entry = by_preset[preset].get(classifier, {}).get(scheme.value, {})
                epochs = dict(zip(entry.get("folds", []), entry.get("fold_epochs", [])))
                row.append(
                    f"{_mean([epochs[f] for f in folds]):.0f}"
                    if epochs and all(f in epochs for f in folds)
                    else "-"
                )
            if len(folds) < 5:
                row[1] += f" (fold{'s' if len(folds) > 1 else ''} {', '.join(str(f + 1) for f in folds)})"
            lines.append("| " + " | ".join(row) + " |")
            compared += 1
    if not compared:
        raise CompareError("the reports share no classifier, scheme and fold to compare")
    seconds = [
        f"`{p}`{_baseline_note(by_preset[p])} "
        + ", ".join(f"{s} CV {v:.0f} s" for s, v in sorted(by_preset[p].get("seconds", {}).items()))
        for p in [reference] + others
    ]
    lines += [
        "",
        "Wall time per scheme, as each run recorded it (it moves with the machine's load): "
        + "; ".join(seconds)
        + ".",
    ]
    return "\n".join(lines) + "\n"

"""OTP accuracy per fifth of each participant's episodes: generic vs personalised.

The shape of the paper's table (generic published model: 92.2, 81.6, 71.6,
71.4, 76.5 % on the 1st..5th 20 % of each participant's episodes). Protocol:

- generic: cross-validation by participant (contiguous groups in file order):
  an OTP classifier trained on the other participants, tested on every fifth;
- personalised: the same generic model adapted before fifth n (n >= 2) on the
  participant's episodes of fifths 1..n-1 (`policy.personalise`), tested on
  fifth n; fifth 1 has nothing to adapt on, so it equals the generic one.

Labels are the retraining labels (`policy.retrain`): the OTP the robot used
at each start.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from tqdm import tqdm

from policy.decision_log import DecisionLog
from policy.features import FeatureRecipe, apply_rule, recipe_for_preset
from policy.folds import NUM_FOLDS, participant_fold_of_session
from policy.labels import classes_of, windows
from policy.personalise import PersonaliseConfig, adapt_model, adaptation_set
from policy.retrain import LabelRules, build_labels, set_threads, training_arrays
from policy.train import TrainPreset, train_classifier

PAPER_GENERIC_BY_FIFTH = (92.2, 81.6, 71.6, 71.4, 76.5)


def fifth_of_episodes(episodes: np.ndarray, fifths: int = NUM_FOLDS) -> dict[int, int]:
    """Episode number -> which fifth of the session's episodes it is in (0-based)."""
    unique = np.unique(episodes)
    return {int(e): int(rank * fifths // len(unique)) for rank, e in enumerate(unique)}


@dataclass
class FifthScores:
    correct: list[int] = field(default_factory=lambda: [0] * NUM_FOLDS)
    total: list[int] = field(default_factory=lambda: [0] * NUM_FOLDS)

    def add(self, fifth: int, predicted: np.ndarray, labels: np.ndarray) -> None:
        self.correct[fifth] += int(np.sum(predicted == labels))
        self.total[fifth] += int(len(labels))

    @property
    def percent(self) -> list[float | None]:
        return [100.0 * c / t if t else None for c, t in zip(self.correct, self.total)]


@dataclass
class PersonalisationResult:
    sessions: list[str]
    preset: str
    configs: dict[str, PersonaliseConfig]  # label -> adaptation settings
    generic: FifthScores
    personalised: dict[str, FifthScores]  # label -> scores
    per_participant: dict[str, dict[str, list[float | None]]]
    adapt_seconds: list[float]
    seconds: float = 0.0

    def gain_last_three(self, label: str) -> float | None:
        g, p = self.generic.percent[2:], self.personalised[label].percent[2:]
        pairs = [(a, b) for a, b in zip(g, p) if a is not None and b is not None]
        return float(np.mean([b - a for a, b in pairs])) if pairs else None

    def as_dict(self) -> dict:
        return {
            "sessions": self.sessions,
            "preset": self.preset,
            "personalisation": {label: c.as_dict() for label, c in self.configs.items()},
            "otp_accuracy_by_fifth_pct": {
                "generic": self.generic.percent,
                **{f"personalised ({label})": s.percent for label, s in self.personalised.items()},
                "paper_generic": list(PAPER_GENERIC_BY_FIFTH),
            },
            "samples_by_fifth": self.generic.total,
            "gain_last_three_fifths_points": {
                label: self.gain_last_three(label) for label in self.personalised
            },
            "per_participant": self.per_participant,
            "adapt_seconds": {
                "median": float(np.median(self.adapt_seconds)) if self.adapt_seconds else None,
                "max": float(np.max(self.adapt_seconds)) if self.adapt_seconds else None,
            },
            "seconds": round(self.seconds, 1),
        }


def _predict(model, x: np.ndarray) -> np.ndarray:
    model.eval()
    with torch.inference_mode():
        return model(torch.from_numpy(x)).argmax(-1).numpy()


def evaluate_personalisation(
    logs: Sequence[DecisionLog],
    preset: TrainPreset,
    configs: dict[str, PersonaliseConfig] | None = None,
    folds: int = NUM_FOLDS,
    seed: int = 0,
    rules: LabelRules = LabelRules(quality_weight={}),
    progress: bool = True,
    threads: int | None = None,
    recipe: FeatureRecipe | None = None,
) -> PersonalisationResult:
    """Run the protocol above on one session per participant (file order = fold order).

    Each entry of `configs` is scored on the same generic models (default: method "both"). `recipe`
    makes the generic model's windows (default: the preset's, `recipe_for_preset`, as `cv` and `train`).
    """
    recipe = recipe or recipe_for_preset(preset.name)
    configs = configs or {"both": PersonaliseConfig()}
    started = time.perf_counter()
    set_threads(threads)
    fold_of = participant_fold_of_session(len(logs), folds)
    generic, personal = FifthScores(), {label: FifthScores() for label in configs}
    per_participant: dict[str, dict[str, list[float | None]]] = {}
    adapt_seconds: list[float] = []
    classes = len(classes_of("otp"))
    bar = tqdm(
        total=len(logs),
        desc=f"personalisation ({preset.name}, {', '.join(configs)})",
        unit="participant",
        disable=not progress,
    )
    for fold in range(folds):
        train_logs = [log for log, f in zip(logs, fold_of) if f != fold]
        labelled = build_labels(train_logs, "otp", rules)
        x, y = training_arrays(train_logs, labelled, "otp", np.random.default_rng([seed, fold]), recipe)
        base = train_classifier(x, y, classes, preset, seed=seed + fold).model
        for log, f in zip(logs, fold_of):
            if f != fold:
                continue
            g_scores, p_scores = FifthScores(), {label: FifthScores() for label in configs}
            test = build_labels([log], "otp", rules)
            fifth_map = fifth_of_episodes(log.session.episode)
            fifth = np.array([fifth_map[int(e)] for e in test.samples.episode], np.int64)
            pose = [np.ascontiguousarray(log.session.pose, np.float32)]
            first_episode = {
                n: min((e for e, q in fifth_map.items() if q == n), default=None) for n in range(NUM_FOLDS)
            }
            for n in range(NUM_FOLDS):
                at = np.flatnonzero(fifth == n)
                if len(at) == 0:
                    continue
                x_test = apply_rule(windows(pose, test.samples.take(at)), recipe.rule)
                y_test = test.samples.label[at].astype(np.int64)
                generic_predicted = _predict(base, x_test)
                for scores in (generic, g_scores):
                    scores.add(n, generic_predicted, y_test)
                for label, config in configs.items():
                    predicted = generic_predicted
                    if n > 0 and first_episode[n] is not None:
                        data = adaptation_set([log], "otp", [first_episode[n]], config, rules, recipe.rule)
                        model, info = adapt_model(copy.deepcopy(base), data, config)
                        adapt_seconds.append(float(info.get("seconds", 0.0)))
                        predicted = _predict(model, x_test)
                    for scores in (personal[label], p_scores[label]):
                        scores.add(n, predicted, y_test)
            per_participant[log.name] = {
                "generic": g_scores.percent,
                **{label: sc.percent for label, sc in p_scores.items()},
            }
            bar.update()
    bar.close()
    return PersonalisationResult(
        [log.name for log in logs],
        preset.name,
        configs,
        generic,
        personal,
        per_participant,
        adapt_seconds,
        time.perf_counter() - started,
    )


def personalisation_markdown(result: PersonalisationResult, command: str = "") -> str:
    def cell(v: float | None) -> str:
        return "-" if v is None else f"{v:.1f}"

    head = "| model | " + " | ".join(f"{n + 1}. fifth" for n in range(NUM_FOLDS)) + " |"
    lines = [head, "|---" * (NUM_FOLDS + 1) + "|"]
    lines.append(
        "| paper, generic (published) | " + " | ".join(f"{v:.1f}" for v in PAPER_GENERIC_BY_FIFTH) + " |"
    )
    lines.append(
        "| generic (CV by participant) | " + " | ".join(cell(v) for v in result.generic.percent) + " |"
    )
    for label, scores in result.personalised.items():
        lines.append(f"| personalised ({label}) | " + " | ".join(cell(v) for v in scores.percent) + " |")
    lines.append("| OTP samples | " + " | ".join(str(t) for t in result.generic.total) + " |")
    gains = ", ".join(f"{label} {cell(result.gain_last_three(label))}" for label in result.personalised)
    lines += [
        "",
        f"Mean gain over generic on the last three fifths (points): {gains}. {len(result.sessions)} participants, "
        f"preset `{result.preset}`, adaptation median {np.median(result.adapt_seconds) if result.adapt_seconds else 0:.1f} s "
        f"(max {max(result.adapt_seconds, default=0):.1f} s) per update, whole run {result.seconds:.0f} s.",
    ]
    if command:
        lines += ["", f"Command: `{command}`"]
    return "\n".join(lines) + "\n"

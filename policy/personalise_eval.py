"""OTP accuracy per fifth of each participant's episodes: generic vs personalised.

The shape of the paper's table (generic published model: 92.2, 81.6, 71.6,
71.4, 76.5 % on the 1st..5th 20 % of each participant's episodes). Protocol:

- generic: cross-validation by participant (contiguous groups in file order):
  an OTP classifier trained on the other participants, tested on every fifth;
- personalised, once per fifth (`Schedule(config)`, the paper's protocol): the
  same generic model adapted before fifth n (n >= 2) on the participant's
  episodes of fifths 1..n-1 (`policy.personalise`), tested on fifth n; fifth 1
  has nothing to adapt on, so it equals the generic one;
- personalised online (`Schedule(config, every_episodes=K)`, what the console's
  hot swap does during a session): before every episode the model is adapted
  on all of that participant's earlier episodes and scores that episode only;
  the prior recalibration (one forward pass) runs before every episode, the
  fine-tune every K episodes (the prior is then recomputed on the fine-tuned
  model). Scores are aggregated by the fifth each episode is in.

An episode is never scored by a model that saw it (`PersonalisationResult.trace`
records, per scored episode, the last episode its adaptation used).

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
from policy.personalise import (
    PersonaliseConfig,
    adapt_model,
    adaptation_set,
    config_from_text,
    finetune,
    prior_shift,
)
from policy.retrain import LabelRules, build_labels, set_threads, training_arrays
from policy.train import TrainPreset, train_classifier

PAPER_GENERIC_BY_FIFTH = (92.2, 81.6, 71.6, 71.4, 76.5)
# The console's hot swap every few minutes (docs/PERSONALISATION.md: `simstudy --personalise-every 3`) at about
# 1.4 minutes per simulated episode (synth, 60 min: 38-50 episodes): a fine-tune every 2 episodes.
ONLINE_EVERY_EPISODES = 2


@dataclass(frozen=True)
class Schedule:
    """When the evaluation updates an adaptation: once before each fifth (`every_episodes` None) or online."""

    config: PersonaliseConfig = PersonaliseConfig()
    every_episodes: int | None = None  # online: prior before every episode, fine-tune every K episodes

    def __post_init__(self) -> None:
        if self.every_episodes is not None and self.every_episodes < 1:
            raise ValueError(f"every episodes must be 1 or more, got {self.every_episodes}")

    @property
    def online(self) -> bool:
        return self.every_episodes is not None

    def as_dict(self) -> dict:
        return {**self.config.as_dict(), "every_episodes": self.every_episodes}


def schedule_from_text(text: str, base: PersonaliseConfig = PersonaliseConfig()) -> Schedule:
    """`KEY=VALUE,...` of `PersonaliseConfig` fields (on top of `base`) and `every` (K episodes online, or
    `fifth`), e.g. `method=prior,prior_half_life=2,every=1`; a ValueError names what is wrong."""
    config, rest = config_from_text(text, base, extra=("every",))
    value = rest.get("every", "fifth")
    if value == "fifth":
        return Schedule(config, None)
    if not value.isdigit() or int(value) < 1:
        raise ValueError(f"variant {text!r}: every must be a number of episodes (1 or more) or fifth")
    return Schedule(config, int(value))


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
    configs: dict[str, Schedule]  # label -> adaptation settings and schedule
    generic: FifthScores
    personalised: dict[str, FifthScores]  # label -> scores
    per_participant: dict[str, dict[str, list[float | None]]]
    adapt_seconds: dict[str, list[float]]  # label -> wall seconds of each update (fine-tune and/or prior)
    seconds: float = 0.0
    previous: FifthScores = field(default_factory=FifthScores)  # the previous episode's last OTP, no model
    oracle: FifthScores = field(default_factory=FifthScores)  # the majority OTP of the participant's fifth
    trace: dict[str, list[tuple[str, int, int]]] = field(default_factory=dict)
    # label -> (session, scored episode, last episode the adaptation used; -1: none)
    finetune_seconds: dict[str, list[float]] = field(default_factory=dict)  # online: each fine-tune alone

    def gain_last_three(self, label: str) -> float | None:
        g, p = self.generic.percent[2:], self.personalised[label].percent[2:]
        pairs = [(a, b) for a, b in zip(g, p) if a is not None and b is not None]
        return float(np.mean([b - a for a, b in pairs])) if pairs else None

    def update_seconds(self, label: str, finetunes: bool = False) -> dict[str, float | int | None]:
        values = (self.finetune_seconds if finetunes else self.adapt_seconds).get(label, [])
        return {
            "updates": len(values),
            "median": float(np.median(values)) if values else None,
            "max": float(np.max(values)) if values else None,
        }

    def as_dict(self) -> dict:
        return {
            "sessions": self.sessions,
            "preset": self.preset,
            "personalisation": {label: c.as_dict() for label, c in self.configs.items()},
            "otp_accuracy_by_fifth_pct": {
                "generic": self.generic.percent,
                **{f"personalised ({label})": s.percent for label, s in self.personalised.items()},
                "previous_episode_otp": self.previous.percent,
                "oracle_fifth_majority": self.oracle.percent,
                "paper_generic": list(PAPER_GENERIC_BY_FIFTH),
            },
            "samples_by_fifth": self.generic.total,
            "gain_last_three_fifths_points": {
                label: self.gain_last_three(label) for label in self.personalised
            },
            "per_participant": self.per_participant,
            "adapt_seconds": {label: self.update_seconds(label) for label in self.personalised},
            "finetune_seconds": {label: self.update_seconds(label, True) for label in self.finetune_seconds},
            "seconds": round(self.seconds, 1),
        }


def _logits(model, x: np.ndarray) -> np.ndarray:
    model.eval()
    with torch.inference_mode():
        return model(torch.from_numpy(x)).numpy()


def _predict(model, x: np.ndarray) -> np.ndarray:
    return _logits(model, x).argmax(-1)


def _as_schedule(entry: PersonaliseConfig | Schedule) -> Schedule:
    return entry if isinstance(entry, Schedule) else Schedule(entry)


def _per_fifth(base, log, x_test, fifth, first_episode, schedule, rules, rule, seconds) -> np.ndarray:
    """Predictions of the model adapted once before each fifth on the fifths before it (fifth 1: generic)."""
    predicted = _predict(base, x_test)
    for n in range(1, NUM_FOLDS):
        at = np.flatnonzero(fifth == n)
        if len(at) == 0 or first_episode[n] is None:
            continue
        started = time.perf_counter()
        data = adaptation_set([log], "otp", [first_episode[n]], schedule.config, rules, rule)
        model, _ = adapt_model(copy.deepcopy(base), data, schedule.config)
        predicted[at] = _predict(model, x_test[at])
        seconds.append(time.perf_counter() - started)
    return predicted


def _online(base, log, x_test, episode, schedule, rules, rule, seconds, tune_seconds, trace) -> np.ndarray:
    """Predictions of each episode by the model adapted just before it on every earlier episode."""
    config, every = schedule.config, schedule.every_episodes or 1
    finetunes, prior = config.method in ("finetune", "both"), config.method in ("prior", "both")
    predicted = _predict(base, x_test)
    whole = adaptation_set([log], "otp", [None], config, rules, rule)  # cut before each episode below
    model, tuned_at, tuned_seen = base, None, -1
    probs = torch.softmax(torch.from_numpy(_logits(base, whole.x)), -1).numpy() if prior else None
    for k, e in enumerate(np.unique(episode).tolist()):
        at = np.flatnonzero(episode == e)
        started = time.perf_counter()
        data = whole.before(e, config.recency_half_life)  # episodes before e only
        if len(data.y) == 0:
            trace.append((log.name, e, -1))
            continue
        seen = int(data.source_episode.max())
        if finetunes and (tuned_at is None or k - tuned_at >= every):
            torch.set_num_threads(max(1, config.threads))
            model, _, tuned = finetune(copy.deepcopy(base), data, config)
            tuned_at, tuned_seen = k, seen
            tune_seconds.append(tuned)
            if prior:
                probs = torch.softmax(torch.from_numpy(_logits(model, whole.x)), -1).numpy()
        logits = _logits(model, x_test[at])
        if prior:
            logits = logits + prior_shift(probs[whole.source_episode < e], data, config)
        predicted[at] = logits.argmax(-1)
        seconds.append(time.perf_counter() - started)
        trace.append((log.name, e, seen if prior else tuned_seen))
    return predicted


def _previous_episode_otp(test, at_rows: np.ndarray) -> np.ndarray:
    """Each sample's prediction by the last OTP label of the participant's previous episode (-1: none)."""
    episodes, labels, rows = (
        test.samples.episode[at_rows],
        test.samples.label[at_rows],
        test.samples.row[at_rows],
    )
    out = np.full(len(at_rows), -1, np.int64)
    last: int | None = None
    for e in np.unique(episodes).tolist():
        mine = np.flatnonzero(episodes == e)
        if last is not None:
            out[mine] = last
        last = int(labels[mine[np.argmax(rows[mine])]])
    return out


def evaluate_personalisation(
    logs: Sequence[DecisionLog],
    preset: TrainPreset,
    configs: dict[str, PersonaliseConfig | Schedule] | None = None,
    folds: int = NUM_FOLDS,
    seed: int = 0,
    rules: LabelRules = LabelRules(quality_weight={}),
    progress: bool = True,
    threads: int | None = None,
    recipe: FeatureRecipe | None = None,
) -> PersonalisationResult:
    """Run the protocol above on one session per participant (file order = fold order).

    Each entry of `configs` (a `Schedule`, or a `PersonaliseConfig` adapted once per fifth) is scored on the
    same generic models (default: method "both" once per fifth). `recipe` makes the generic model's windows
    (default: the preset's, `recipe_for_preset`, as `cv` and `train`).
    """
    recipe = recipe or recipe_for_preset(preset.name)
    schedules = {label: _as_schedule(c) for label, c in (configs or {"both": PersonaliseConfig()}).items()}
    started = time.perf_counter()
    set_threads(threads)
    fold_of = participant_fold_of_session(len(logs), folds)
    generic, previous, oracle = FifthScores(), FifthScores(), FifthScores()
    personal = {label: FifthScores() for label in schedules}
    per_participant: dict[str, dict[str, list[float | None]]] = {}
    adapt_seconds: dict[str, list[float]] = {label: [] for label in schedules}
    trace: dict[str, list[tuple[str, int, int]]] = {label: [] for label in schedules}
    tune_seconds: dict[str, list[float]] = {label: [] for label, sc in schedules.items() if sc.online}
    classes = len(classes_of("otp"))
    bar = tqdm(
        total=len(logs),
        desc=f"personalisation ({preset.name}, {', '.join(schedules)})",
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
            test = build_labels([log], "otp", rules)
            fifth_map = fifth_of_episodes(log.session.episode)
            order = np.lexsort((test.samples.row, test.samples.episode))
            episode = test.samples.episode[order]
            fifth = np.array([fifth_map[int(e)] for e in episode], np.int64)
            pose = [np.ascontiguousarray(log.session.pose, np.float32)]
            x_test = apply_rule(windows(pose, test.samples.take(order)), recipe.rule)
            y_test = test.samples.label[order].astype(np.int64)
            first_episode = {
                n: min((e for e, q in fifth_map.items() if q == n), default=None) for n in range(NUM_FOLDS)
            }
            predictions = {"generic": _predict(base, x_test)}
            for label, schedule in schedules.items():
                predictions[label] = (
                    _online(
                        base,
                        log,
                        x_test,
                        episode,
                        schedule,
                        rules,
                        recipe.rule,
                        adapt_seconds[label],
                        tune_seconds[label],
                        trace[label],
                    )
                    if schedule.online
                    else _per_fifth(
                        base,
                        log,
                        x_test,
                        fifth,
                        first_episode,
                        schedule,
                        rules,
                        recipe.rule,
                        adapt_seconds[label],
                    )
                )
            last_otp = _previous_episode_otp(test, order)
            mine = {name: FifthScores() for name in predictions}
            for n in range(NUM_FOLDS):
                at = np.flatnonzero(fifth == n)
                if len(at) == 0:
                    continue
                for name, predicted in predictions.items():
                    for scores in (generic if name == "generic" else personal[name], mine[name]):
                        scores.add(n, predicted[at], y_test[at])
                previous.add(n, last_otp[at], y_test[at])
                oracle.add(n, np.full(len(at), np.bincount(y_test[at]).argmax()), y_test[at])
            per_participant[log.name] = {name: scores.percent for name, scores in mine.items()}
            bar.update()
    bar.close()
    return PersonalisationResult(
        [log.name for log in logs],
        preset.name,
        schedules,
        generic,
        personal,
        per_participant,
        adapt_seconds,
        time.perf_counter() - started,
        previous,
        oracle,
        trace,
        tune_seconds,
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
    lines.append(
        "| previous episode's OTP (no model) | " + " | ".join(cell(v) for v in result.previous.percent) + " |"
    )
    lines.append(
        "| oracle: the majority OTP of the participant's fifth (sees the labels) | "
        + " | ".join(cell(v) for v in result.oracle.percent)
        + " |"
    )
    lines.append("| OTP samples | " + " | ".join(str(t) for t in result.generic.total) + " |")
    gains = ", ".join(f"{label} {cell(result.gain_last_three(label))}" for label in result.personalised)
    times = "; ".join(
        f"{label}: {u['updates']} updates, median {u['median'] or 0:.2f} s, max {u['max'] or 0:.2f} s"
        for label, u in ((label, result.update_seconds(label)) for label in result.personalised)
    )
    lines += [
        "",
        f"Mean gain over generic on the last three fifths (points): {gains}. {len(result.sessions)} participants, "
        f"preset `{result.preset}`, whole run {result.seconds:.0f} s. Adaptation wall time per update: {times}.",
    ]
    if command:
        lines += ["", f"Command: `{command}`"]
    return "\n".join(lines) + "\n"

"""Training labels from decision logs, and a new bundle trained on them.

Rules (docs/PERSONALISATION.md):
- labels come from what was actually executed: the key times in the robot
  state and the OTP in force at each start, as `policy.labels` derives them
  from a FACT file;
- a rejected (or vetoed) proposal is a negative ("wait") at that time: the
  steps of the vote window that made the policy say "go";
- an OTP change is an OTP label: the 5 s before the decision get the OTP the
  operator chose;
- a manual primitive with no proposal is a positive the policy missed: the
  5 s before it are "go" samples, weighted up;
- observer labels weight or filter executed examples (by default episodes
  rated BAD are dropped; the operator's explicit corrections are kept).

Weights are applied by repetition (weight 2 = two copies, 0.5 = kept with
probability 0.5), so the published trainer (`policy.train`) is used unchanged.
"""

from __future__ import annotations

import shutil
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, field
from enum import IntEnum
from pathlib import Path

import numpy as np
from tqdm import tqdm

from policy.bundle import PolicyBundle, save_bundle
from policy.dataset import combined_fingerprint, session_fingerprint
from policy.decision_log import DecisionLog, LoggedDecision
from policy.fact_schema import Otp
from policy.features import PUBLISHED_RECIPE, FeatureRecipe, apply_rule, augment_windows
from policy.labels import (
    CLASSIFIERS,
    GO,
    OTP_STEPS,
    POSITIVE_STEPS,
    WAIT,
    WINDOW_STEPS,
    SampleSet,
    balance,
    classes_of,
    key_times,
    oversample_otp,
    session_samples,
    windows,
)
from policy.proposal_floor import recommended_floor, with_proposal_floor
from policy.temporal import context_rule, context_vector, history_windows
from policy.train import TrainPreset, set_torch_threads, train_classifier
from policy.vocabulary import DECISION_FOR_PRIMITIVE, OTP_CLASSIFIER, TIMING_CLASSIFIER, DecisionAction


class Source(IntEnum):
    """Where a training sample's label came from."""

    EXECUTED = 0  # robot state key times (what was done)
    REJECTED = 1  # a proposal the operator rejected or vetoed: "wait" then
    OTP_CHANGE = 2  # the operator changed the proposed OTP
    MISSED = 3  # a manual primitive with no proposal: "go" the policy did not say


@dataclass(frozen=True)
class LabelRules:
    quality_weight: Mapping[str, float] = field(
        default_factory=lambda: {"GOOD": 1.0, "NEUTRAL": 1.0, "BAD": 0.0}
    )
    unlabelled_weight: float = 1.0
    correction_weight: float = 2.0  # each explicit operator correction counts this many times
    negative_actions: tuple[str, ...] = (DecisionAction.REJECT.value, DecisionAction.VETO.value)
    vote_steps: int = 5  # rows of the vote window before a rejected proposal (0.5 s)
    veto_search_s: float = 3.0  # a vetoed primitive's key time lies within this after the proposal

    def as_dict(self) -> dict:
        out = asdict(self)
        out["quality_weight"] = dict(self.quality_weight)
        out["negative_actions"] = list(self.negative_actions)
        return out


@dataclass
class LabelledSet:
    """Samples of one classifier with a weight and a source per sample."""

    samples: SampleSet
    weight: np.ndarray  # float64
    source: np.ndarray  # int8 Source codes

    def __len__(self) -> int:
        return len(self.samples)

    def take(self, index: np.ndarray) -> LabelledSet:
        return LabelledSet(self.samples.take(index), self.weight[index], self.source[index])

    @staticmethod
    def concat(parts: Sequence[LabelledSet]) -> LabelledSet:
        return LabelledSet(
            SampleSet.concat([p.samples for p in parts]),
            np.concatenate([p.weight for p in parts]) if parts else np.zeros(0),
            np.concatenate([p.source for p in parts]) if parts else np.zeros(0, np.int8),
        )

    def counts(self) -> dict[str, int]:
        return {s.name.lower(): int(np.sum(self.source == s)) for s in Source}


def _samples(session: int, rows: np.ndarray, label: int | np.ndarray, episodes: np.ndarray) -> SampleSet:
    rows = np.asarray(rows, np.int32)
    return SampleSet(
        session=np.full(len(rows), session, np.int32),
        row=rows,
        label=np.broadcast_to(np.asarray(label, np.int8), rows.shape).copy(),
        episode=np.asarray(episodes, np.int64),
    )


def _rows_up_to(end: int, steps: int) -> np.ndarray:
    """The `steps` rows ending at `end` (inclusive) that have a full window."""
    return np.arange(max(end - steps + 1, WINDOW_STEPS - 1), end + 1)


def _corrections(
    log: DecisionLog, index: int, classifier: str, rules: LabelRules
) -> tuple[list[SampleSet], list[Source], np.ndarray]:
    """Samples the operator's explicit actions imply for `classifier`, and executed rows they override."""
    s = log.session
    parts: list[SampleSet] = []
    sources: list[Source] = []
    overridden = np.zeros(len(s), bool)
    for d in log.decisions:
        point = d.point
        if point is None:
            continue
        if classifier == OTP_CLASSIFIER:
            if d.action == DecisionAction.CHANGE_OTP and d.executed_otp in Otp.texts():
                rows = _rows_up_to(log.row_at(d.time_s), OTP_STEPS)
                parts.append(_samples(index, rows, Otp(d.executed_otp).code, s.episode[rows]))
                sources.append(Source.OTP_CHANGE)
                overridden[rows] = True
            continue
        if TIMING_CLASSIFIER[point] != classifier:
            continue
        if d.action in rules.negative_actions:
            rows = _rows_up_to(log.row_at(d.policy_time_s), rules.vote_steps)
            parts.append(_samples(index, rows, WAIT, s.episode[rows]))
            sources.append(Source.REJECTED)
            overridden[rows] = True
            if (
                d.action == DecisionAction.VETO
            ):  # the vetoed primitive started: its key time is not a positive
                t0 = log.row_at(d.policy_time_s)
                t1 = log.row_at(d.policy_time_s + rules.veto_search_s)
                key = key_times(s).of(classifier)
                for k in key[(key >= t0) & (key <= t1)]:
                    overridden[max(k - POSITIVE_STEPS, 0) : k] = True
        elif d.action == DecisionAction.MANUAL and d.proposal_id is None and _starts_primitive_of(d, point):
            rows = _rows_up_to(log.row_at(d.time_s) - 1, POSITIVE_STEPS)
            parts.append(_samples(index, rows, GO, s.episode[rows]))
            sources.append(Source.MISSED)
            overridden[rows] = True
    return parts, sources, overridden


def _starts_primitive_of(d: LoggedDecision, point: str) -> bool:
    """A manual command is that point's "go" only if it started that point's primitive (a hand-made RETRACT at
    START_TRANSFER skips the reach, a storage exchange is not learned: no positive). The live server records
    the point the robot was at in the decision's details."""
    return d.executed_primitive is None or DECISION_FOR_PRIMITIVE.get(d.executed_primitive) == point


def episode_weights(log: DecisionLog, episodes: np.ndarray, rules: LabelRules) -> np.ndarray:
    out = np.empty(len(episodes), np.float64)
    cache: dict[int, float] = {}
    for i, e in enumerate(episodes.tolist()):
        if e not in cache:
            quality = log.quality_of(e)
            cache[e] = (
                rules.unlabelled_weight if quality is None else float(rules.quality_weight.get(quality, 1.0))
            )
        out[i] = cache[e]
    return out


def session_labels(
    log: DecisionLog, index: int, classifier: str, rules: LabelRules = LabelRules()
) -> LabelledSet:
    """All weighted samples of one classifier from one log (timing negatives not yet down-sampled)."""
    classes_of(classifier)  # raises on an unknown name
    executed = session_samples(log.session, index, classifier)
    parts, sources, overridden = _corrections(log, index, classifier, rules)
    keep = ~overridden[executed.row]
    executed = executed.take(np.flatnonzero(keep))
    sets = [
        LabelledSet(
            executed,
            episode_weights(log, executed.episode, rules),
            np.full(len(executed), Source.EXECUTED, np.int8),
        )
    ]
    for part, source in zip(parts, sources):
        sets.append(
            LabelledSet(
                part, np.full(len(part), rules.correction_weight), np.full(len(part), source, np.int8)
            )
        )
    merged = LabelledSet.concat(sets)
    # A row labelled by two corrections (e.g. two rejections 0.2 s apart) counts once: the later one wins.
    _, last = np.unique(merged.samples.row[::-1], return_index=True)
    return merged.take(np.sort(len(merged) - 1 - last))


def build_labels(
    logs: Sequence[DecisionLog], classifier: str, rules: LabelRules = LabelRules()
) -> LabelledSet:
    return LabelledSet.concat([session_labels(log, i, classifier, rules) for i, log in enumerate(logs)])


def repeat_by_weight(weight: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Indices with each sample repeated floor(w) times plus once more with probability frac(w)."""
    whole = np.floor(weight).astype(np.int64)
    whole += rng.random(len(weight)) < (weight - whole)
    return np.repeat(np.arange(len(weight)), whole)


def training_inputs(
    logs: Sequence[DecisionLog],
    labelled: LabelledSet,
    classifier: str,
    rng: np.random.Generator,
    recipe: FeatureRecipe = PUBLISHED_RECIPE,
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray]:
    """Windows, context vectors (None without a context rule) and labels ready to train on: executed
    timing samples balanced, corrections all kept; augmented (a window with its whole history), feature
    rule applied and OTP over-sampled by `recipe`; the context as policy.temporal builds it."""
    poses = [np.ascontiguousarray(log.session.pose, np.float32) for log in logs]
    executed = labelled.take(np.flatnonzero(labelled.source == Source.EXECUTED))
    corrections = labelled.take(np.flatnonzero(labelled.source != Source.EXECUTED))
    if classifier != OTP_CLASSIFIER:
        executed = executed.take(np.flatnonzero(executed.weight > 0))
        balanced = balance(executed.samples, rng)
        keep = np.isin(_keys(executed.samples), _keys(balanced))
        executed = executed.take(np.flatnonzero(keep))
    chosen = LabelledSet.concat([executed, corrections])
    chosen = chosen.take(repeat_by_weight(chosen.weight, rng))
    samples, y = chosen.samples, chosen.samples.label.astype(np.int64)
    if recipe.context:
        steps = context_rule(recipe.context).steps
        history = history_windows(poses, samples.session, samples.row, steps)
    else:
        history = windows(poses, samples)
    if recipe.augment:
        history = augment_windows(history, rng)
    x = apply_rule(history[:, -WINDOW_STEPS:], recipe.rule)
    context = context_vector(history, recipe.rule, recipe.context) if recipe.context else None
    if classifier == OTP_CLASSIFIER and recipe.otp_oversampling != "none":  # never with a context rule
        x, y = oversample_otp(x, y, rng, mirror=recipe.otp_oversampling == "published")
    return x, context, y


def training_arrays(
    logs: Sequence[DecisionLog],
    labelled: LabelledSet,
    classifier: str,
    rng: np.random.Generator,
    recipe: FeatureRecipe = PUBLISHED_RECIPE,
) -> tuple[np.ndarray, np.ndarray]:
    """Windows and labels of `training_inputs` (the window only)."""
    x, _, y = training_inputs(logs, labelled, classifier, rng, recipe)
    return x, y


def _keys(samples: SampleSet) -> np.ndarray:
    return samples.session.astype(np.int64) << 32 | samples.row.astype(np.int64)


@dataclass(frozen=True)
class RetrainProgress:
    """Where `retrain_bundle` is: after each training epoch of each classifier."""

    classifier: str
    classifier_index: int  # 0-based, of `classifiers`
    classifiers: int
    epoch: int
    max_epochs: int

    @property
    def fraction(self) -> float:
        """Share of the work done (early stopping jumps ahead to the next classifier)."""
        return min(
            1.0, (self.classifier_index + self.epoch / max(self.max_epochs, 1)) / max(self.classifiers, 1)
        )


def _epoch_reporter(on_progress, classifier: str, index: int, max_epochs: int):
    """`policy.train`'s per-epoch callback, turned into RetrainProgress reports (None: no reporting)."""
    if on_progress is None:
        return None

    def epoch_done(epoch: int, _train_loss: float, _validation_loss: float) -> None:
        on_progress(RetrainProgress(classifier, index, len(CLASSIFIERS), epoch, max_epochs))

    return epoch_done


def set_threads(threads: int | None) -> None:
    """One thread by default (policy.train.DEFAULT_THREADS); more only on a machine to itself."""
    if threads is None:
        set_torch_threads()
    else:
        import torch

        torch.set_num_threads(max(1, int(threads)))


def log_fingerprints(logs: Sequence[DecisionLog]) -> list[str]:
    return [session_fingerprint(log.session) for log in logs]


def retrain_bundle(
    logs: Sequence[DecisionLog],
    out_dir: str | Path,
    preset: TrainPreset,
    *,
    parent: PolicyBundle | None = None,
    rules: LabelRules = LabelRules(),
    seed: int = 0,
    command: str | None = None,
    progress: bool = True,
    threads: int | None = None,
    on_progress: Callable[[RetrainProgress], None] | None = None,
    recipe: FeatureRecipe | None = None,
) -> PolicyBundle:
    """Train the four classifiers on decision logs into a new bundle that records its parent and sessions.

    `recipe` (default: the parent's, or the published recipe without a parent) makes the
    windows and says the model kind (`ensemble`: each classifier's logistic and boosting members
    are fitted on the same windows, and on their context vectors if the recipe has a context rule);
    it is recorded in the new bundle.

    `on_progress`, if given, is called after every epoch (from the calling thread). The new bundle records its
    recommended proposal floor (policy.proposal_floor's rule on `logs`' sessions), as `train` does, so a hot
    swap to it in assist keeps a floor.
    """
    if not logs:
        raise ValueError("no sessions to learn from")
    set_threads(threads)
    if recipe is None:
        recipe = parent.recipe if parent else PUBLISHED_RECIPE
    trained, samples, epochs, counts, members = {}, {}, {}, {}, {}
    for i, classifier in enumerate(
        tqdm(CLASSIFIERS, desc=f"retraining ({preset.name})", unit="classifier", disable=not progress)
    ):
        rng = np.random.default_rng([seed, 77, i])
        labelled = build_labels(logs, classifier, rules)
        x, context, y = training_inputs(logs, labelled, classifier, rng, recipe)
        if len(np.unique(y)) < 2:
            raise ValueError(
                f"classifier {classifier!r}: the sessions give only class(es) {sorted(set(y.tolist()))} of "
                f"{list(classes_of(classifier))}; do they contain whole episodes?"
            )
        epoch_done = _epoch_reporter(on_progress, classifier, i, preset.max_epochs)
        result = train_classifier(
            x, y, len(classes_of(classifier)), preset, seed=seed + i, progress=epoch_done
        )
        trained[classifier] = (result.model.weights(), result.mean, result.std)
        samples[classifier], epochs[classifier], counts[classifier] = len(y), result.epochs, labelled.counts()
        if recipe.model == "ensemble":  # the logistic and boosting members on the same windows
            from policy.comparison import fit_members

            members[classifier] = fit_members(x, y, len(classes_of(classifier)), seed + i, context=context)
    parent_thresholds = {c: parent.thresholds(c) for c in parent.classifiers} if parent else None
    # The proposal floor is read off the trained bundle (policy.proposal_floor's rule on these sessions), so
    # the bundle is written to a scratch folder first and the floored one is what lands in out_dir.
    out_dir = Path(out_dir)
    scratch = out_dir.with_name(f".{out_dir.name}.unfloored")
    shutil.rmtree(scratch, ignore_errors=True)
    unfloored = save_bundle(
        scratch,
        trained,
        preset=preset.as_dict(),
        seed=seed,
        training_data={
            "fingerprint": combined_fingerprint(log_fingerprints(logs)),
            "sessions": [log.name for log in logs],
            "participants": sorted({log.participant for log in logs if log.participant}),
            "kind": "decision-log",
            "label_sources": counts,
            "label_rules": rules.as_dict(),
        },
        training_samples=samples,
        epochs=epochs,
        thresholds=parent_thresholds,
        parent_version=parent.version if parent else None,
        command=command,
        recipe=recipe,
        members=members or None,
    )
    try:
        floor = recommended_floor(unfloored, [log.session for log in logs], progress=progress)
        return with_proposal_floor(unfloored, floor, out_dir, keep_parent=True)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def label_summary(logs: Sequence[DecisionLog], rules: LabelRules = LabelRules()) -> dict[str, dict]:
    """Per classifier: sample counts by source and by class (what `train --from-db` prints before training)."""
    out = {}
    for classifier in CLASSIFIERS:
        labelled = build_labels(logs, classifier, rules)
        classes = classes_of(classifier)
        out[classifier] = {
            "sources": labelled.counts(),
            "classes": dict(zip(classes, labelled.samples.counts(len(classes)))),
            "dropped_by_observer": int(np.sum((labelled.weight == 0) & (labelled.source == Source.EXECUTED))),
        }
    return out


__all__ = [
    "LabelRules",
    "LabelledSet",
    "LoggedDecision",
    "RetrainProgress",
    "Source",
    "build_labels",
    "label_summary",
    "retrain_bundle",
    "session_labels",
    "training_arrays",
    "training_inputs",
]

"""Per-participant adaptation of a base bundle from that participant's earlier episodes.

Two cheap steps, both bounded so a new version is ready within seconds on
2 CPU cores (e.g. in the questionnaire pause between stages):

1. fine-tune: start from the base weights and train on the participant's
   own samples for at most `max_seconds` / `max_epochs`, batch norm frozen
   (its statistics stay the base's), with an L2 pull toward the base weights
   so a few dozen episodes cannot wreck the model;
2. prior recalibration: shift the output biases by log(q / p), q = the
   participant's recent class frequencies, p = the mean probabilities the
   model gives their samples (a label-shift correction; with drifting
   preferences the recent episodes matter most, so samples are weighted
   by recency with a half-life in episodes, the prior's own if
   `prior_half_life` is set). `prior_pseudo_episodes` shrinks q toward p
   (a Dirichlet prior centred on the model, worth that many episodes): few
   recent episodes then move the biases less, and with none the shift is 0.
   Cheap (one forward pass), so it can run before every episode.

The result is saved as a new immutable bundle whose parent is the base and
whose training data names the participant, the sessions and the episodes used.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch
from torch import nn

from policy.bundle import PolicyBundle, save_bundle
from policy.dataset import combined_fingerprint
from policy.decision_log import DecisionLog
from policy.features import LEGACY_RULE, FeatureRecipe, apply_rule
from policy.labels import TIMING_CLASSIFIERS, SampleSet, classes_of, windows
from policy.model import HandoverCNN
from policy.proposal_floor import inherited_floor
from policy.retrain import LabelRules, build_labels, log_fingerprints
from policy.train import DEFAULT_THREADS

METHODS = ("finetune", "prior", "both")


@dataclass(frozen=True)
class PersonaliseConfig:
    method: str = "both"
    classifiers: tuple[str, ...] = ("otp",)  # timing classifiers can be added; OTP is what drifts
    max_seconds: float = 20.0  # wall-clock cap per classifier
    max_epochs: int = 20
    learning_rate: float = 1e-3
    batch_size: int = 64
    anchor: float = 1e-2  # L2 pull toward the base weights
    recency_half_life: float = 8.0  # episodes; <= 0 weighs all episodes equally
    prior_smoothing: float = 1.0  # pseudo-counts per class in q
    prior_half_life: float | None = None  # episodes, for q and p only; None: recency_half_life
    prior_pseudo_episodes: float = 0.0  # q shrunk toward p by this many episodes' worth of samples
    threads: int = DEFAULT_THREADS  # torch threads; more spin-wait on a shared CPU (policy.train)
    seed: int = 0

    def __post_init__(self) -> None:
        if self.method not in METHODS:
            raise ValueError(
                f"unknown personalisation method {self.method!r}; expected one of {', '.join(METHODS)}"
            )
        for name in self.classifiers:
            classes_of(name)
        if self.prior_pseudo_episodes < 0:
            raise ValueError(f"prior_pseudo_episodes must be >= 0, got {self.prior_pseudo_episodes}")

    @property
    def prior_recency(self) -> float:
        """The recency half-life (episodes) of the prior recalibration."""
        return self.recency_half_life if self.prior_half_life is None else self.prior_half_life

    def as_dict(self) -> dict:
        out = asdict(self)
        out["classifiers"] = list(self.classifiers)
        return out


def config_from_text(
    text: str, base: PersonaliseConfig = PersonaliseConfig(), extra: tuple[str, ...] = ()
) -> tuple[PersonaliseConfig, dict[str, str]]:
    """`KEY=VALUE,...` of `PersonaliseConfig` fields on top of `base`, e.g. `method=prior,prior_half_life=2`
    (`prior_half_life=none`: the fine-tune's). Keys in `extra` are the caller's: returned as text, unparsed.
    A ValueError says what is wrong, starting `variant TEXT:`."""
    fields = [f.name for f in dataclasses.fields(PersonaliseConfig) if f.name != "classifiers"]
    changes: dict = {}
    rest: dict[str, str] = {}
    for part in filter(None, (p.strip() for p in text.split(","))):
        key, sep, value = part.partition("=")
        key, value = key.strip(), value.strip()
        if not sep or not value:
            raise ValueError(f"variant {text!r}: {part!r} is not KEY=VALUE")
        if key in extra:
            rest[key] = value
            continue
        if key not in fields:
            expected = "".join(f"{k} or " for k in extra) + "one of " + ", ".join(fields)
            raise ValueError(f"variant {text!r}: unknown setting {key!r}; expected {expected}")
        default = getattr(base, key)
        try:
            if key == "method":
                changes[key] = value
            elif value == "none" and key == "prior_half_life":
                changes[key] = None
            else:
                changes[key] = int(value) if isinstance(default, int) else float(value)
        except ValueError:
            raise ValueError(f"variant {text!r}: {key} must be a number, got {value!r}") from None
    return dataclasses.replace(base, **changes), rest


def recency_weights(episode_rank: np.ndarray, half_life: float) -> np.ndarray:
    """1 for the latest episode, halving every `half_life` episodes before it."""
    if half_life <= 0 or len(episode_rank) == 0:
        return np.ones(len(episode_rank))
    return 0.5 ** ((episode_rank.max() - episode_rank) / half_life)


@dataclass
class AdaptationSet:
    x: np.ndarray  # (n, 5, 100) float32
    y: np.ndarray  # int64
    w: np.ndarray  # float64 recency weights
    episodes: int  # distinct episodes the samples come from
    rank: np.ndarray | None = None  # each sample's episode rank (0 = the oldest episode)
    label_w: np.ndarray | None = None  # the weights before recency
    source_episode: np.ndarray | None = None  # each sample's episode number in its session

    def before(self, episode: int, half_life: float) -> AdaptationSet:
        """The samples of episodes before `episode` (one session's set), weighed as `adaptation_set` would."""
        if self.rank is None or self.label_w is None or self.source_episode is None:
            raise ValueError("this adaptation set has no episode ranks to select by")
        keep = np.flatnonzero(self.source_episode < episode)
        rank = self.rank[keep] - (self.rank[keep].min() if len(keep) else 0.0)
        label_w = self.label_w[keep]
        return AdaptationSet(
            self.x[keep],
            self.y[keep],
            recency_weights(rank, half_life) * label_w,
            int(len(np.unique(rank))),
            rank,
            label_w,
            self.source_episode[keep],
        )

    def weights(self, half_life: float) -> np.ndarray:
        """The samples' weights with another recency half-life (episodes)."""
        if self.rank is None or self.label_w is None:
            return self.w
        return recency_weights(self.rank, half_life) * self.label_w


def adaptation_set(
    logs: Sequence[DecisionLog],
    classifier: str,
    before_episode: Sequence[int | None],
    config: PersonaliseConfig,
    rules: LabelRules = LabelRules(),
    rule: str = LEGACY_RULE,
) -> AdaptationSet:
    """The participant's samples from episodes before `before_episode[i]` of log i (None: all of it).

    Logs are in time order; episode ranks continue across them for the recency weights. `rule` is the
    base bundle's feature rule (policy.features), applied to the windows.
    """
    labelled = build_labels(logs, classifier, rules)
    keep = labelled.weight > 0
    for i, limit in enumerate(before_episode):
        if limit is not None:
            keep &= ~((labelled.samples.session == i) & (labelled.samples.episode >= limit))
    chosen = labelled.take(np.flatnonzero(keep))
    samples: SampleSet = chosen.samples
    if classifier in TIMING_CLASSIFIERS:  # balance go/wait by weight rather than by discarding
        go = samples.label == 0
        if go.any() and (~go).any():
            chosen.weight[~go] *= go.sum() / (~go).sum()
    rank = samples.session.astype(np.int64) * 10_000 + samples.episode
    _, dense_rank = np.unique(rank, return_inverse=True)
    dense_rank = dense_rank.astype(np.float64)
    w = recency_weights(dense_rank, config.recency_half_life) * chosen.weight
    poses = [np.ascontiguousarray(log.session.pose, np.float32) for log in logs]
    return AdaptationSet(
        apply_rule(windows(poses, samples), rule),
        samples.label.astype(np.int64),
        w,
        int(len(np.unique(rank))),
        dense_rank,
        np.asarray(chosen.weight, np.float64),
        samples.episode.astype(np.int64),
    )


def _probabilities(model: HandoverCNN, x: np.ndarray) -> np.ndarray:
    model.eval()
    with torch.inference_mode():
        return torch.softmax(model(torch.from_numpy(x)), -1).numpy()


def finetune(
    model: HandoverCNN, data: AdaptationSet, config: PersonaliseConfig
) -> tuple[HandoverCNN, int, float]:
    """Bounded fine-tuning in place; returns (model, epochs run, seconds)."""
    started = time.perf_counter()
    torch.manual_seed(config.seed)
    base = {k: v.detach().clone() for k, v in model.named_parameters()}
    x = torch.from_numpy(np.ascontiguousarray(data.x, np.float32))
    y = torch.from_numpy(data.y)
    w = torch.from_numpy((data.w / max(data.w.mean(), 1e-12)).astype(np.float32))
    optimiser = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    loss_fn = nn.CrossEntropyLoss(reduction="none")
    generator = torch.Generator().manual_seed(config.seed)
    epochs = 0
    for epochs in range(1, config.max_epochs + 1):  # noqa: B007 (the count is returned)
        model.eval()  # batch norm keeps the base statistics: a few hundred samples cannot re-estimate them
        order = torch.randperm(len(x), generator=generator)
        for start in range(0, len(order), config.batch_size):
            batch = order[start : start + config.batch_size]
            optimiser.zero_grad(set_to_none=True)
            loss = (loss_fn(model(x[batch]), y[batch]) * w[batch]).mean()
            anchor = sum(((p - base[k]) ** 2).sum() for k, p in model.named_parameters())
            (loss + config.anchor * anchor).backward()
            optimiser.step()
        if time.perf_counter() - started > config.max_seconds:
            break
    return model.eval(), epochs, time.perf_counter() - started


def prior_shift(probs: np.ndarray, data: AdaptationSet, config: PersonaliseConfig) -> np.ndarray:
    """log(q / p) for the model's probabilities `probs` on the samples of `data` (prior's recency weights).

    q = the weighted class counts plus `prior_smoothing` per class, plus `prior_pseudo_episodes` episodes'
    worth of samples spread as p (shrinkage toward the model: q = p and no shift when that dominates)."""
    w = data.weights(config.prior_recency)
    p = (probs * w[:, None]).sum(axis=0) + 1e-6
    p /= p.sum()
    counts = np.bincount(data.y, weights=w, minlength=probs.shape[1]) + config.prior_smoothing
    if config.prior_pseudo_episodes > 0 and data.episodes:
        per_episode = float(data.label_w.sum() if data.label_w is not None else len(data.y)) / data.episodes
        counts = counts + config.prior_pseudo_episodes * per_episode * p
    return np.log(counts / counts.sum() / p)


def shift_bias(model: HandoverCNN, shift: np.ndarray) -> HandoverCNN:
    """Add `shift` to the output biases (in place)."""
    with torch.no_grad():
        model.out.bias += torch.as_tensor(shift, dtype=torch.float32)
    return model


def recalibrate_prior(model: HandoverCNN, data: AdaptationSet, config: PersonaliseConfig) -> np.ndarray:
    """Shift the output biases by log(q / p) (`prior_shift`); returns the shift applied."""
    shift = prior_shift(_probabilities(model, data.x), data, config)
    shift_bias(model, shift)
    return shift


def adapt_classifier(
    base: PolicyBundle, classifier: str, data: AdaptationSet, config: PersonaliseConfig
) -> tuple[HandoverCNN, dict]:
    """A personalised copy of one of the base bundle's classifiers, and what was done to it."""
    return adapt_model(base.torch_model(classifier), data, config)


def adapt_model(
    model: HandoverCNN, data: AdaptationSet, config: PersonaliseConfig
) -> tuple[HandoverCNN, dict]:
    """Adapt `model` (modified in place) to the participant's samples; returns it and what was done."""
    torch.set_num_threads(max(1, config.threads))
    info: dict = {"samples": int(len(data.y)), "episodes": data.episodes}
    if len(data.y) == 0:
        info["note"] = "no samples from this participant yet: base weights kept"
        return model, info
    if config.method in ("finetune", "both"):
        model, epochs, seconds = finetune(model, data, config)
        info.update(epochs=epochs, seconds=round(seconds, 2))
    if config.method in ("prior", "both"):
        info["bias_shift"] = [round(float(v), 4) for v in recalibrate_prior(model, data, config)]
    return model, info


def personalise_bundle(
    base: PolicyBundle,
    logs: Sequence[DecisionLog],
    out_dir: str | Path,
    participant: str,
    before_episode: Sequence[int | None] | None = None,
    config: PersonaliseConfig = PersonaliseConfig(),
    command: str | None = None,
) -> PolicyBundle:
    """Save a participant-specific version of `base` adapted on `logs` (that participant's sessions, in order)."""
    if not logs:
        raise ValueError(f"no sessions of participant {participant!r} to adapt on")
    limits = list(before_episode) if before_episode is not None else [None] * len(logs)
    if len(limits) != len(logs):
        raise ValueError(f"before_episode has {len(limits)} entries for {len(logs)} sessions")
    started = time.perf_counter()
    classifiers: dict[str, tuple[dict, np.ndarray, np.ndarray]] = {}
    details: dict[str, dict] = {}
    members: dict[str, dict[str, np.ndarray]] = {}
    for name in base.classifiers:
        entry = base.manifest.classifiers[name]
        if name in config.classifiers:
            data = adaptation_set(logs, name, limits, config, rule=base.feature_rule)
            model, details[name] = adapt_classifier(base, name, data, config)
            weights = model.weights()
        else:
            weights = base.weights[name]
            members[name] = base.members.get(name, {})  # an ensemble not adapted stays the generic ensemble
        classifiers[name] = (weights, np.array(entry.input_mean), np.array(entry.input_std))
    return save_bundle(
        out_dir,
        classifiers,
        preset=base.manifest.preset,
        seed=config.seed,
        training_data={
            "kind": "personalised",
            "participant": participant,
            "base_version": base.version,
            "sessions": [log.name for log in logs],
            "before_episode": limits,
            "fingerprint": combined_fingerprint(log_fingerprints(logs)),
            "personalisation": config.as_dict(),
            "adaptation": details,
            "seconds": round(time.perf_counter() - started, 2),
        },
        training_samples={n: d.get("samples", 0) for n, d in details.items()},
        thresholds={n: base.thresholds(n) for n in base.classifiers},
        parent_version=base.version,
        cv_metrics=base.manifest.cv_metrics,
        command=command,
        recipe=FeatureRecipe(base.feature_rule, augment=False, otp_oversampling="none"),
        members=members,
        proposal_floor=inherited_floor(base, details),  # the floors of the classifiers not adapted
    )

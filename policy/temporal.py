"""Temporal context: summary features of the last few seconds of pose, beside the 0.5 s window.

One rule for training (`context_arrays`, from a session's rows) and serving (policy.runner, from the
frames the runner has kept in a `FrameHistory`); both end in `context_vector`, so both compute the
same numbers from the same frames:

- the history is the last `steps` frames ending at the window's last step (the window is its last
  `WINDOW_STEPS` frames); where fewer frames exist (the start of a session, or a runner whose window
  restarted after a gap or a reset) the history is padded by repeating its earliest frame;
- the history goes through the bundle's feature rule (policy.features.apply_rule) as one window, so
  under `body-v1` it is centred and scaled by its own mean shoulders and an unseen keypoint reads 0
  (whatever the frame carried: zeros in FACT rows, the last seen values in a runner), which is why a
  context rule needs `body-v1`;
- `summary` features, per keypoint: the mean and the standard deviation over the history of x, y
  and z, the change from the history's first step to its last and over its last second (10 steps),
  and the fraction of its steps in which the keypoint was seen: 13 values x 25 keypoints = 325;
- `cue` features (rules `*-cue-*`), what tells a start cue from a distractor in the simulator's
  description (docs/SIMULATION.md) in general terms: per hand, how long the wrist has been held
  above its shoulder up to now (as a share of the history), the share of the history it was up, its
  height above the shoulder now, how far it is held toward the camera over the last second, its
  distance from the nose now (a hand at the head or mouth: scratching, drinking), its mean speed over
  the last second and over the history (crafting winds down); both hands up now (stretching); the
  head's rise over the history and where it looks over the last second: 17 values.

A bundle records its rule as `context_rule` in its manifest (policy.bundle); absent: no context.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from policy.features import BODY_V1, FeatureRecipe, apply_rule, augment_windows
from policy.keypoints import KEYPOINT_INDEX, NUM_KEYPOINTS, POSE_DIM, VALUES_PER_KEYPOINT
from policy.labels import WINDOW_STEPS, SampleSet, balance

CONTEXT_STEPS = 30  # 3 s at 10 Hz
RECENT_STEPS = 10  # the "last second"
SUMMARY_FEATURES = 13 * NUM_KEYPOINTS
CUE_FEATURES = 17
CONTEXT_FEATURES = SUMMARY_FEATURES  # the `summary-3s-v1` rule's width


@dataclass(frozen=True)
class ContextRule:
    steps: int  # history length in 0.1 s steps
    cue: bool = False  # the cue features after the summary

    @property
    def width(self) -> int:
        return SUMMARY_FEATURES + (CUE_FEATURES if self.cue else 0)


CONTEXT_RULES: dict[str, ContextRule] = {
    "summary-3s-v1": ContextRule(30),
    "summary-5s-v1": ContextRule(50),
    "summary-cue-3s-v1": ContextRule(30, cue=True),
    "summary-cue-5s-v1": ContextRule(50, cue=True),
}
MAX_CONTEXT_STEPS = max(r.steps for r in CONTEXT_RULES.values())


def context_rule(name: str) -> ContextRule:
    if name not in CONTEXT_RULES:
        raise ValueError(f"unknown context rule {name!r}; this code knows {', '.join(CONTEXT_RULES)}")
    return CONTEXT_RULES[name]


def check_context(name: str | None, feature_rule: str, otp_oversampling: str) -> str | None:
    """A recipe's context rule, or a one-line error saying why it cannot be used with the rest."""
    if name is None:
        return None
    context_rule(name)
    if feature_rule != BODY_V1:
        raise ValueError(
            f"temporal context {name!r} needs the {BODY_V1} feature rule, not {feature_rule!r} (under "
            "other rules a dropped keypoint reads differently in training and serving)"
        )
    if otp_oversampling != "none":
        raise ValueError(
            f"temporal context {name!r} needs OTP over-sampling 'none', not {otp_oversampling!r} "
            "(over-sampled windows have no history)"
        )
    return name


def history_windows(
    poses: Sequence[np.ndarray], session: np.ndarray, row: np.ndarray, steps: int
) -> np.ndarray:
    """(n, steps, 100) float32: rows `row - steps + 1 .. row` of each sample's session, rows before the
    session's first repeated from row 0 (the padding rule of the module docstring)."""
    out = np.empty((len(row), steps, POSE_DIM), np.float32)
    offsets = np.arange(-(steps - 1), 1)
    for s in np.unique(session):
        at = np.flatnonzero(session == s)
        out[at] = poses[s][np.maximum(row[at, None] + offsets, 0)]
    return out


def pad_history(frames: np.ndarray, steps: int) -> np.ndarray:
    """The last `steps` of `frames` (k, 100), padded at the front by repeating the earliest (serving)."""
    frames = np.asarray(frames)[-steps:]
    if len(frames) == steps:
        return frames
    return np.concatenate([np.repeat(frames[:1], steps - len(frames), axis=0), frames])


class FrameHistory:
    """A runner's last frames (cleaned, before the feature rule), up to the longest rule's history."""

    def __init__(self, steps: int = MAX_CONTEXT_STEPS):
        self._frames = np.zeros((steps, POSE_DIM), np.float32)
        self._count = 0

    def clear(self) -> None:
        self._count = 0

    def push(self, pose: np.ndarray) -> None:
        self._frames[:-1] = self._frames[1:]
        self._frames[-1] = pose
        self._count = min(self._count + 1, len(self._frames))

    def history(self, steps: int) -> np.ndarray:
        """(steps, 100): the frames kept since the last clear, padded as training pads a session start."""
        if self._count == 0:
            raise ValueError("no frames kept")
        return pad_history(self._frames[len(self._frames) - self._count :], steps)


def _summary(k: np.ndarray) -> list[np.ndarray]:
    coords, seen = k[..., :3], (k[..., 3] > 0).astype(np.float64)
    recent = min(RECENT_STEPS, k.shape[-3])
    parts = [
        coords.mean(axis=-3),
        coords.std(axis=-3),
        coords[..., -1, :, :] - coords[..., 0, :, :],
        coords[..., -1, :, :] - coords[..., -recent, :, :],
    ]
    return [p.reshape(*p.shape[:-2], -1) for p in parts] + [seen.mean(axis=-2)]


_NOSE, _EARS = KEYPOINT_INDEX["nose"], [KEYPOINT_INDEX["left_ear"], KEYPOINT_INDEX["right_ear"]]
_WRISTS = [KEYPOINT_INDEX["left_wrist"], KEYPOINT_INDEX["right_wrist"]]
_SHOULDERS = [KEYPOINT_INDEX["left_shoulder"], KEYPOINT_INDEX["right_shoulder"]]


def _trailing_run(up: np.ndarray) -> np.ndarray:
    """(..., steps) booleans -> (...,) how many of the last steps in a row are True."""
    steps = up.shape[-1]
    down = ~up[..., ::-1]
    return np.where(down.any(axis=-1), down.argmax(axis=-1), steps).astype(np.float64)


def _cue(k: np.ndarray) -> list[np.ndarray]:
    """The 17 cue features of body-frame histories k (..., steps, 25, 4); y grows downwards, z is
    negative toward the camera; a keypoint not seen is (0, 0, 0) with confidence 0. Both hands at
    once: arrays (..., steps, 2) for the left and the right hand."""
    steps = k.shape[-3]
    recent = min(RECENT_STEPS, steps)
    seen = k[..., 3] > 0
    wrist, shoulder, nose = k[..., _WRISTS, :], k[..., _SHOULDERS, :], k[..., _NOSE, None, :]
    wrist_seen = seen[..., _WRISTS]
    both = wrist_seen & seen[..., _SHOULDERS]
    height = np.where(both, shoulder[..., 1] - wrist[..., 1], 0.0)  # > 0: above the shoulder
    up = both & (height > 0)
    toward = np.where(both, shoulder[..., 2] - wrist[..., 2], 0.0)  # > 0: toward the camera
    head = np.hypot(wrist[..., -1, :, 0] - nose[..., -1, :, 0], wrist[..., -1, :, 1] - nose[..., -1, :, 1])
    head_seen = wrist_seen[..., -1, :] & seen[..., -1, _NOSE, None]
    moved = wrist_seen[..., 1:, :] & wrist_seen[..., :-1, :]
    speed = np.where(moved, np.linalg.norm(np.diff(wrist[..., :3], axis=-3), axis=-1), 0.0)
    last = recent - 1
    per_hand = [
        _trailing_run(np.moveaxis(up, -2, -1)) / steps,
        up.mean(axis=-2),
        height[..., -1, :],
        toward[..., -recent:, :].mean(axis=-2),
        np.where(head_seen, head, 0.0),
        speed[..., -last:, :].sum(axis=-2) / np.maximum(moved[..., -last:, :].sum(axis=-2), 1),
        speed.sum(axis=-2) / np.maximum(moved.sum(axis=-2), 1),
    ]
    nose_seen = seen[..., _NOSE]
    nose_y = np.where(nose_seen, k[..., _NOSE, 1], 0.0)
    ears_x = k[..., _EARS, 0].mean(axis=-1)
    look = np.where(nose_seen & seen[..., _EARS].all(axis=-1), k[..., _NOSE, 0] - ears_x, 0.0)
    return (
        [p[..., hand] for hand in (0, 1) for p in per_hand]
        + [
            height[..., -1, :].min(axis=-1),  # both hands up: stretching
            nose_y[..., 0] - nose_y[..., -1],  # > 0: the head came up
            look[..., -recent:].mean(axis=-1),
        ]
    )


def context_vector(history: np.ndarray, feature_rule: str, rule: str) -> np.ndarray:
    """(..., steps, 100) raw histories -> (..., width) float32 context features by `rule` (the one
    function training and serving both call)."""
    spec = context_rule(rule)
    if history.shape[-2] != spec.steps:
        raise ValueError(
            f"context rule {rule!r} needs {spec.steps} steps of history, got {history.shape[-2]}"
        )
    k = apply_rule(history, feature_rule).astype(np.float64)
    k = k.reshape(*k.shape[:-1], NUM_KEYPOINTS, VALUES_PER_KEYPOINT)
    parts = _summary(k) + ([c[..., None] for c in _cue(k)] if spec.cue else [])
    return np.concatenate(parts, axis=-1).astype(np.float32)


def context_features(history: np.ndarray, rule: str) -> np.ndarray:
    """(..., steps, 100) raw histories -> (..., 325) summary features under feature rule `rule` (any
    history length; the `summary` part of `context_vector`)."""
    k = apply_rule(history, rule).astype(np.float64)
    k = k.reshape(*k.shape[:-1], NUM_KEYPOINTS, VALUES_PER_KEYPOINT)
    return np.concatenate(_summary(k), axis=-1).astype(np.float32)


def context_arrays(
    poses: Sequence[np.ndarray],
    classifier: str,
    samples: SampleSet,
    rng: np.random.Generator,
    training: bool,
    recipe: FeatureRecipe,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Windows, context vectors and labels for a classifier under a recipe with a context rule (the
    training side of the one rule): timing sets balanced; when training (and the recipe augments), a
    window's augmentation drawn once for its whole history so the context moves with it."""
    if recipe.context is None:
        raise ValueError("the recipe has no context rule")
    if classifier != "otp":
        samples = balance(samples, rng)
    history = history_windows(poses, samples.session, samples.row, context_rule(recipe.context).steps)
    if training and recipe.augment:
        history = augment_windows(history, rng)
    window = apply_rule(history[:, -WINDOW_STEPS:], recipe.rule)
    context = context_vector(history, recipe.rule, recipe.context)
    return window, context, samples.label.astype(np.int64)

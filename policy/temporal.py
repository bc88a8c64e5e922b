"""Temporal context: summary features of the last few seconds of pose, beside the 0.5 s window.

One rule for training (policy.dataset, from a session's rows) and serving (policy.runner, from the
frames the runner has kept), so both compute the same numbers from the same frames:

- the history is the last `steps` frames ending at the window's last step (the window is its last
  `WINDOW_STEPS` frames); where fewer frames exist (the start of a session, or a runner whose window
  restarted after a gap) the history is padded by repeating its earliest frame;
- the history goes through the bundle's feature rule (policy.features.apply_rule) as one window, so
  under `body-v1` it is centred and scaled by its own mean shoulders and an unseen keypoint reads 0;
- the features, per keypoint: the mean and the standard deviation over the history of x, y and z,
  the change from the history's first step to its last and over its last second (10 steps), and the
  fraction of its steps in which the keypoint was seen: 13 values x 25 keypoints = 325.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from policy.features import apply_rule
from policy.keypoints import NUM_KEYPOINTS, POSE_DIM, VALUES_PER_KEYPOINT

CONTEXT_STEPS = 30  # 3 s at 10 Hz
RECENT_STEPS = 10  # the "last second" change
CONTEXT_FEATURES = 13 * NUM_KEYPOINTS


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


def context_features(history: np.ndarray, rule: str) -> np.ndarray:
    """(..., steps, 100) raw histories -> (..., CONTEXT_FEATURES) float32 summary features."""
    k = apply_rule(history, rule).astype(np.float64)
    k = k.reshape(*k.shape[:-1], NUM_KEYPOINTS, VALUES_PER_KEYPOINT)
    coords, seen = k[..., :3], (k[..., 3] > 0).astype(np.float64)
    recent = min(RECENT_STEPS, k.shape[-3])
    parts = [
        coords.mean(axis=-3),
        coords.std(axis=-3),
        coords[..., -1, :, :] - coords[..., 0, :, :],
        coords[..., -1, :, :] - coords[..., -recent, :, :],
    ]
    flat = [p.reshape(*p.shape[:-2], -1) for p in parts] + [seen.mean(axis=-2)]
    return np.concatenate(flat, axis=-1).astype(np.float32)

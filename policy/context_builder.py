"""The serving side of policy.temporal: one runner's context vector per step, in few numpy calls.

`policy.temporal.context_vector` is the reference: training calls it on many histories at once, and
it stays the definition of the features. A `ContextBuilder` computes the same float32 vector for the
one history a runner has each step, bit for bit (tests/policy/test_context_builder.py): the same
operations on the same values in the same order, so the same roundings. Numpy sums over the
history's steps (an outer axis) one step after another and over a last axis pairwise; each sum here
runs over the same axis of an array of the same layout as the reference's, the normalised
coordinates go through float32 as the reference's feature rule returns them, and means and standard
deviations are the sums divided by the count as `np.mean` and `np.std` compute them. What it saves
is the reference's generality: the feature rule and the summary written for one (steps, 100)
history with the index arrays fixed at construction, no `np.mean` / `np.std` / `np.linalg.norm`
wrappers, the outputs written into one preallocated vector. Only `body-v1` (the one feature rule a
context rule may use, policy.temporal.check_context).

One builder per runner (it keeps buffers, so it is not shared between threads).
"""

from __future__ import annotations

import numpy as np

from policy.body_window import BodyWindow
from policy.features import BODY_V1
from policy.keypoints import KEYPOINT_INDEX, NUM_KEYPOINTS
from policy.temporal import RECENT_STEPS, SUMMARY_FEATURES, context_rule

_NOSE = KEYPOINT_INDEX["nose"]
_COORDS = NUM_KEYPOINTS * 3


def _pair(name: str) -> slice:
    """The left and the right keypoint of `name` as a slice (they sit side by side): a view, not a copy."""
    left, right = KEYPOINT_INDEX[f"left_{name}"], KEYPOINT_INDEX[f"right_{name}"]
    assert right == left + 1, name
    return slice(left, right + 1)


_EARS, _WRISTS, _SHOULDERS = _pair("ear"), _pair("wrist"), _pair("shoulder")


class ContextBuilder:
    """`vector(history)` = `policy.temporal.context_vector(history, "body-v1", rule)` for one
    (steps, 100) float32 history."""

    def __init__(self, rule: str, feature_rule: str = BODY_V1):
        spec = context_rule(rule)
        if feature_rule != BODY_V1:
            raise ValueError(
                f"temporal context {rule!r} is served under {BODY_V1} only, not {feature_rule!r}"
            )
        self.rule, self.steps, self.cue, self.width = rule, spec.steps, spec.cue, spec.width
        self._recent = min(RECENT_STEPS, spec.steps)
        self._body = BodyWindow(spec.steps)
        self._out = np.empty(spec.width)
        o = self._out[:SUMMARY_FEATURES]
        # the summary's five blocks: mean, std, change over the history, over its last second, seen
        self._mean, self._std, self._all, self._last = (
            o[i * _COORDS : (i + 1) * _COORDS].reshape(NUM_KEYPOINTS, 3) for i in range(4)
        )
        self._seen = o[4 * _COORDS :]
        # the cue block: 7 per-hand values for the left hand, the same for the right, then 3
        if spec.cue:
            self._hands = self._out[SUMMARY_FEATURES : SUMMARY_FEATURES + 14].reshape(2, 7).T

    def vector(self, history: np.ndarray) -> np.ndarray:
        self._body.check(history, f"context rule {self.rule!r}")
        coords, seen = self._body.coords(history)
        self._summary(coords, seen)
        if self.cue:
            self._cues(coords, seen)
        return self._out.astype(np.float32)

    def _summary(self, c: np.ndarray, seen: np.ndarray) -> None:
        steps = self.steps
        total = np.add.reduce(c, axis=0)
        np.true_divide(total, steps, out=self._mean)
        dev = c - total / steps
        np.multiply(dev, dev, out=dev)
        np.sqrt(np.add.reduce(dev, axis=0) / steps, out=self._std)
        np.subtract(c[-1], c[0], out=self._all)
        np.subtract(c[-1], c[-self._recent], out=self._last)
        np.true_divide(np.add.reduce(seen, axis=0), steps, out=self._seen)

    def _cues(self, c: np.ndarray, seen: np.ndarray) -> None:
        """policy.temporal._cue, both hands at once ((steps, 2) arrays, left then right)."""
        steps, recent = self.steps, self._recent
        last = recent - 1
        wrist = c[:, _WRISTS]
        wrist_seen = seen[:, _WRISTS]
        both = wrist_seen & seen[:, _SHOULDERS]
        above = np.where(both[..., None], c[:, _SHOULDERS] - wrist, 0.0)  # shoulder - wrist, both seen
        height, toward = above[..., 1], above[..., 2]  # > 0: above the shoulder; toward the camera
        up = both & (height > 0)
        nose = c[-1, _NOSE]
        head = np.hypot(wrist[-1, :, 0] - nose[0], wrist[-1, :, 1] - nose[1])
        moved = wrist_seen[1:] & wrist_seen[:-1]
        step = wrist[1:] - wrist[:-1]
        speed = np.where(moved, np.sqrt(np.add.reduce(step * step, axis=-1)), 0.0)
        down = ~up[::-1]
        h = self._hands  # (7, 2) view of the output
        np.true_divide(np.where(down.any(axis=0), down.argmax(axis=0), steps), steps, out=h[0])
        np.true_divide(np.add.reduce(up, axis=0), steps, out=h[1])
        h[2] = height[-1]
        np.true_divide(np.add.reduce(toward[-recent:], axis=0), recent, out=h[3])
        h[4] = np.where(wrist_seen[-1] & seen[-1, _NOSE], head, 0.0)
        np.true_divide(
            np.add.reduce(speed[-last:], axis=0),
            np.maximum(np.add.reduce(moved[-last:], axis=0), 1),
            out=h[5],
        )
        np.true_divide(np.add.reduce(speed, axis=0), np.maximum(np.add.reduce(moved, axis=0), 1), out=h[6])
        nose_seen = seen[:, _NOSE]
        nose_y = np.where(nose_seen, c[:, _NOSE, 1], 0.0)
        ears_x = np.add.reduce(c[:, _EARS, 0], axis=-1) / 2
        look = np.where(nose_seen & seen[:, _EARS].all(axis=-1), c[:, _NOSE, 0] - ears_x, 0.0)
        tail = self._out[SUMMARY_FEATURES + 14 :]
        tail[0] = height[-1].min()
        tail[1] = nose_y[0] - nose_y[-1]
        tail[2] = np.add.reduce(look[-recent:]) / recent

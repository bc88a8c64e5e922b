"""The `body-v1` feature rule for one window at a time, for the runner (policy.features is the reference).

`BodyWindow(steps)` computes `policy.features.apply_rule(w, "body-v1")` for one float32 (steps, 100)
window, bit for bit (tests/policy/test_context_builder.py): the same operations on the same values in
the same order (the centre's sum over the steps one after another, the scale's over the last axis
pairwise, as numpy does both in the reference; float32 inputs promoted to float64 exactly where the
reference copies the window to float64 first), the division rounded to float32 as it is written (as
the reference's final cast rounds it), no per-call generality. `window` is the rule's float32 output; `coords` the float64 coordinates of that output
and which keypoints each step saw (what policy.context_builder summarises).

One per runner (it keeps a buffer, so it is not shared between threads).
"""

from __future__ import annotations

import numpy as np

from policy.keypoints import KEYPOINT_INDEX, NUM_KEYPOINTS, POSE_DIM, VALUES_PER_KEYPOINT

_MIN_SCALE = 1e-6  # policy.features: a window whose mean shoulder width is below this has no body
_LS, _RS = KEYPOINT_INDEX["left_shoulder"], KEYPOINT_INDEX["right_shoulder"]


class BodyWindow:
    def __init__(self, steps: int):
        self.steps = steps
        self._rounded = np.empty((steps, NUM_KEYPOINTS, 3), np.float32)

    def check(self, w: np.ndarray, what: str) -> None:
        if w.shape != (self.steps, POSE_DIM) or w.dtype != np.float32:
            raise ValueError(
                f"{what} needs a float32 history of shape ({self.steps}, {POSE_DIM}), got {w.dtype} {w.shape}"
            )

    def _normalise(self, w: np.ndarray, out: np.ndarray) -> np.ndarray | None:
        """The rule's coordinates of the seen keypoints into `out` (float32 (steps, 25, 3): computed in
        float64 and rounded once, as the rule returns them); the (steps, 25) keypoints seen, or None if
        the window has no body (then every coordinate is 0 and `out` is left as it was)."""
        k = w.reshape(self.steps, NUM_KEYPOINTS, VALUES_PER_KEYPOINT)  # float32 values, exact in float64
        seen = k[:, :, 3] > 0
        both = seen[:, _LS] & seen[:, _RS]
        n = int(np.count_nonzero(both))
        safe_n = max(n, 1)
        shoulders = k[:, _LS : _RS + 1].astype(np.float64)
        ls, rs = shoulders[:, 0], shoulders[:, 1]
        centre = np.add.reduce(0.5 * (ls[:, :3] + rs[:, :3]) * both[:, None], axis=0) / safe_n
        width = np.sqrt(np.add.reduce(np.square(ls[:, :2] - rs[:, :2]), axis=-1))
        scale = np.add.reduce(width * both) / safe_n
        if n == 0 or not scale > _MIN_SCALE:
            return None
        np.divide(k[:, :, :3] - centre, scale, out=out)  # float32 minus float64: in float64
        return seen

    def coords(self, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rule's coordinates of `w` as float64 (steps, 25, 3), and the keypoints seen."""
        seen = self._normalise(w, self._rounded)
        if seen is None:
            return np.zeros((self.steps, NUM_KEYPOINTS, 3)), w.reshape(self.steps, NUM_KEYPOINTS, -1)[
                ..., 3
            ] > 0
        return np.where(seen[..., None], self._rounded, np.float64(0.0)), seen

    def window(self, w: np.ndarray) -> np.ndarray:
        """`apply_rule(w, "body-v1")`: float32 (steps, 100), a new array."""
        out = np.empty((self.steps, NUM_KEYPOINTS, VALUES_PER_KEYPOINT), np.float32)
        coords = out[..., :3]
        seen = self._normalise(w, coords)
        if seen is None:
            coords[:] = 0.0
        else:
            np.copyto(coords, 0.0, where=~seen[..., None])
        out[..., 3] = w.reshape(out.shape)[..., 3]
        return out.reshape(self.steps, POSE_DIM)

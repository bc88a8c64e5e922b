"""When the exchange happened, read from a FACT file's pose keypoints (the "exchange" label rule).

The published "transfer complete" label makes the 5 s before the teleoperator's
tuck "go". When the tuck comes less than 5 s after the gripper reached the OTP,
every step the robot waits there is "go" in training, so a model that learned
it retracts as soon as the gripper arrives, before the object changed hands.
The exchange rule labels "go" only once the exchange has happened: the
participant's hand withdrawing (with or without the object).

Detected from what every FACT file holds, not from simulator internals:

- extension of each wrist = its distance from the midpoint of the shoulders
  (x, y, z), divided by the shoulder width (x, y): 1.2-1.6 with the hand out at
  the gripper, 0.6-1.0 once pulled back to the body;
- a row counts only when that wrist and both shoulders are seen (confidence > 0);
  a 3-row running median removes single-frame detector glitches;
- per transfer, from the reach's start to the tuck: the wrist "nearest the
  gripper" is the one with the highest extension over the transfer; the
  exchange is the first row, after that wrist's extension peaked (running
  maximum), at which it has fallen `WITHDRAW_DROP` shoulder widths below the
  peak.

No withdrawal found (the wrist or the shoulders not seen on at least
`MIN_SEEN_SHARE` of the transfer's rows, or no drop of `WITHDRAW_DROP` before
the tuck): the fallback is the `FALLBACK_STEPS` rows (1 s) before the tuck, the
part of the published window that the teleoperator's reaction time puts after
the exchange. Each fallback is counted (`ExchangeRows.fallbacks`).
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from policy.keypoints import KEYPOINT_INDEX, VALUES_PER_KEYPOINT

WITHDRAW_DROP = 0.3  # shoulder widths below the peak extension
MIN_SEEN_SHARE = 0.5  # of a transfer's rows with the wrist and both shoulders seen
FALLBACK_STEPS = 10  # 1 s before the tuck when no withdrawal is found
_WRISTS = ("left_wrist", "right_wrist")
_MIN_SHOULDER_WIDTH = 1e-3


@dataclass(frozen=True)
class ExchangeRows:
    """Per tuck (key time of "transfer complete"): the row the exchange was detected at, or -1."""

    tucks: np.ndarray  # int64 key rows
    exchange: np.ndarray  # int64, -1 = not found (fallback used)

    @property
    def fallbacks(self) -> int:
        return int((self.exchange < 0).sum())


def _columns(name: str) -> slice:
    start = VALUES_PER_KEYPOINT * KEYPOINT_INDEX[name]
    return slice(start, start + VALUES_PER_KEYPOINT)


def wrist_extension(pose: np.ndarray) -> np.ndarray:
    """(rows, 2) extension of the left and right wrist in shoulder widths; NaN where not seen.

    `pose` is a session's (rows, 100) keypoint array in FACT order.
    """
    left, right = pose[:, _columns("left_shoulder")], pose[:, _columns("right_shoulder")]
    width = np.linalg.norm(left[:, :2] - right[:, :2], axis=1)
    shoulders_seen = (left[:, 3] > 0) & (right[:, 3] > 0) & (width > _MIN_SHOULDER_WIDTH)
    middle = (left[:, :3] + right[:, :3]) / 2.0
    out = np.full((len(pose), len(_WRISTS)), np.nan)
    for i, name in enumerate(_WRISTS):
        wrist = pose[:, _columns(name)]
        seen = shoulders_seen & (wrist[:, 3] > 0)
        distance = np.linalg.norm(wrist[:, :3] - middle, axis=1)
        out[seen, i] = distance[seen] / width[seen]
    return out


def _running_median3(x: np.ndarray) -> np.ndarray:
    """Median of each row and its neighbours, ignoring NaN (NaN stays NaN where the row itself is)."""
    if len(x) < 3:
        return x.copy()
    padded = np.concatenate([x[:1], x, x[-1:]])
    with warnings.catch_warnings():  # an all-NaN neighbourhood is NaN, as wanted
        warnings.simplefilter("ignore", RuntimeWarning)
        med = np.nanmedian(np.stack([padded[:-2], padded[1:-1], padded[2:]]), axis=0)
    med[np.isnan(x)] = np.nan
    return med


def withdrawal_row(extension: np.ndarray) -> int:
    """Index into one transfer's (rows, 2) extension of the detected withdrawal, or -1."""
    n = len(extension)
    if n == 0:
        return -1
    best, best_peak = -1, -np.inf
    for i in range(extension.shape[1]):
        e = extension[:, i]
        if np.isfinite(e).sum() < MIN_SEEN_SHARE * n:
            continue
        peak = np.nanmax(e)
        if peak > best_peak:
            best, best_peak = i, peak
    if best < 0:
        return -1
    e = _running_median3(extension[:, best])
    filled = np.where(np.isnan(e), -np.inf, e)
    running_peak = np.maximum.accumulate(filled)
    dropped = np.isfinite(e) & (e <= running_peak - WITHDRAW_DROP)
    hits = np.flatnonzero(dropped)
    return int(hits[0]) if len(hits) else -1


def exchange_rows(pose: np.ndarray, reaches: np.ndarray, tucks: np.ndarray) -> ExchangeRows:
    """The exchange row of each tuck, searched from the last reach start before it (and after the
    previous tuck) up to the tuck; `reaches` and `tucks` are sorted key rows of one session."""
    ext = wrist_extension(pose)
    found = np.full(len(tucks), -1, np.int64)
    previous = 0
    for j, tuck in enumerate(tucks.astype(np.int64)):
        before = reaches[(reaches >= previous) & (reaches < tuck)]
        start = int(before[-1]) if len(before) else max(previous, int(tuck) - 50)
        hit = withdrawal_row(ext[start:tuck])
        if hit >= 0:
            found[j] = start + hit
        previous = int(tuck) + 1
    return ExchangeRows(tucks.astype(np.int64), found)


def exchange_positive_mask(
    pose: np.ndarray, reaches: np.ndarray, tucks: np.ndarray, steps: int
) -> np.ndarray:
    """Rows that are "go" for "transfer complete" by the exchange rule: from the exchange to the tuck
    (the tuck row excluded), at most `steps` rows; the fallback rows where no exchange was found."""
    rows = exchange_rows(pose, reaches, tucks)
    mask = np.zeros(len(pose), bool)
    for tuck, at in zip(rows.tucks, rows.exchange):
        first = int(tuck) - FALLBACK_STEPS if at < 0 else int(at)
        mask[max(first, int(tuck) - steps, 0) : int(tuck)] = True
    return mask

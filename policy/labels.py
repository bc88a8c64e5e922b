"""Training samples of the published policy, built from FACT sessions.

A sample is a window of 5 pose steps (the step and the 4 before it) inside
one session, referenced by (session index, window end row) so an hour of
data is not copied 5 times. Labels come from the robot state (FACT_FORMAT):

- timing classifiers (`episode_start`, `transfer_start`, `transfer_complete`):
  the 50 steps before each key time are positives (class 0, "go"); every other
  step is a negative (class 1, "wait"), down-sampled with `balance`.
  That is the `published` label rule. The `exchange` rule (policy/label_exchange.py)
  differs for `transfer_complete` only: the positives start once the exchange
  has happened (the participant's hand withdrawing, read from the keypoints),
  at most 50 steps before the tuck. `labels_for_preset` gives each preset's rule.
- `otp`: the steps within 5 s before episode starts and transfer starts,
  labelled with the `handover status` at that key time (LEFT / MIDDLE / RIGHT).

`oversample_otp` is the published training-set augmentation; it is only ever
applied to training windows (cv.py), never to a test fold.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from policy.fact_schema import ArmStatus, BaseStatus, Otp, Status
from policy.fact_session import FactSession
from policy.keypoints import MIRROR_PERMUTATION, NUM_KEYPOINTS, POSE_DIM, VALUES_PER_KEYPOINT
from policy.label_exchange import exchange_positive_mask
from policy.vocabulary import OTP_CLASSIFIER, TIMING_CLASSIFIER

WINDOW_STEPS = 5  # the step and the 4 before it (0.5 s at 10 Hz)
POSITIVE_STEPS = 50  # 5 s before a key time
OTP_STEPS = 50  # 5 s before episode and transfer starts

TIMING_CLASSIFIERS: tuple[str, ...] = tuple(TIMING_CLASSIFIER.values())  # episode_start, transfer_start, ...
CLASSIFIERS: tuple[str, ...] = TIMING_CLASSIFIERS + (OTP_CLASSIFIER,)
BINARY_CLASSES: tuple[str, ...] = ("go", "wait")  # class 0 = the key time is near
OTP_CLASSES: tuple[str, ...] = tuple(member.value for member in Otp)  # LEFT, MIDDLE, RIGHT = enum codes
GO, WAIT = 0, 1
LEFT, MIDDLE, RIGHT = (Otp.LEFT.code, Otp.MIDDLE.code, Otp.RIGHT.code)

PUBLISHED_LABELS = "published"  # the 50 steps before each key time (the paper's rule)
EXCHANGE_LABELS = "exchange"  # transfer complete: from the participant's withdrawal to the tuck
LABEL_RULES: tuple[str, ...] = (PUBLISHED_LABELS, EXCHANGE_LABELS)


def check_labels(rule: str) -> str:
    if rule not in LABEL_RULES:
        raise ValueError(f"unknown label rule {rule!r}; expected one of {', '.join(LABEL_RULES)}")
    return rule


def labels_for_preset(preset_name: str) -> str:
    """The `paper` preset keeps the published labels; every other preset learns from the exchange."""
    return PUBLISHED_LABELS if preset_name == "paper" else EXCHANGE_LABELS


def classes_of(classifier: str) -> tuple[str, ...]:
    if classifier not in CLASSIFIERS:
        raise ValueError(f"unknown classifier {classifier!r}; expected one of {', '.join(CLASSIFIERS)}")
    return OTP_CLASSES if classifier == "otp" else BINARY_CLASSES


@dataclass(frozen=True)
class KeyTimes:
    """Rows (0-based) where each decision was taken by the teleoperator."""

    episode_start: np.ndarray
    transfer_start: np.ndarray
    transfer_complete: np.ndarray

    def of(self, classifier: str) -> np.ndarray:
        return getattr(self, classifier)


def _became(codes: np.ndarray, value: int) -> np.ndarray:
    """Rows where `codes` changes to `value` (row 0 has no previous value, so it never counts)."""
    return np.flatnonzero((codes[1:] == value) & (codes[:-1] != value)) + 1


def key_times(session: FactSession) -> KeyTimes:
    status = session.codes("status")
    arm = session.codes("arm status")
    at_participant = (
        status != Status.OPERATOR_HANDOVER.code
    )  # reaches/tucks at storage are the experimenter's
    reach = _became(arm, ArmStatus.REACHING.code)
    tuck = _became(arm, ArmStatus.TUCKING.code)
    return KeyTimes(
        episode_start=_became(session.codes("base status"), BaseStatus.TO_PARTICIPANT.code),
        transfer_start=reach[at_participant[reach]],
        transfer_complete=tuck[at_participant[tuck]],
    )


@dataclass(frozen=True)
class SampleSet:
    """Samples as parallel arrays; `episode` is the episode a sample belongs to (for by-episode folds)."""

    session: np.ndarray  # int32 index into the session list
    row: np.ndarray  # int32 window end row
    label: np.ndarray  # int8 class index
    episode: np.ndarray  # int64

    def __len__(self) -> int:
        return len(self.row)

    def take(self, index: np.ndarray) -> SampleSet:
        return SampleSet(self.session[index], self.row[index], self.label[index], self.episode[index])

    @staticmethod
    def concat(parts: Sequence[SampleSet]) -> SampleSet:
        if not parts:
            return SampleSet(*(np.zeros(0, t) for t in (np.int32, np.int32, np.int8, np.int64)))
        return SampleSet(
            *(np.concatenate([getattr(p, f) for p in parts]) for f in ("session", "row", "label", "episode"))
        )

    def counts(self, num_classes: int) -> list[int]:
        return np.bincount(self.label, minlength=num_classes).tolist()


def _rows_before(keys: np.ndarray, steps: int, n: int) -> np.ndarray:
    """Boolean mask of the `steps` rows before each key (the key row itself excluded)."""
    mask = np.zeros(n, bool)
    for k in keys:
        mask[max(int(k) - steps, 0) : int(k)] = True
    return mask


def _owner_episode(rows: np.ndarray, keys: np.ndarray, episode: np.ndarray) -> np.ndarray:
    """Episode of the key time that each row leads up to (the next key at or after the row)."""
    nxt = np.searchsorted(keys, rows, side="right")
    return episode[keys[np.minimum(nxt, len(keys) - 1)]]


def timing_positives(
    session: FactSession, classifier: str, labels: str = PUBLISHED_LABELS, keys: KeyTimes | None = None
) -> np.ndarray:
    """Boolean mask of the "go" rows of a timing classifier under label rule `labels`."""
    check_labels(labels)
    keys = key_times(session) if keys is None else keys
    if classifier == "transfer_complete" and labels == EXCHANGE_LABELS:
        return exchange_positive_mask(
            np.asarray(session.pose), keys.transfer_start, keys.transfer_complete, POSITIVE_STEPS
        )
    return _rows_before(keys.of(classifier), POSITIVE_STEPS, len(session))


def session_samples(
    session: FactSession, session_index: int, classifier: str, labels: str = PUBLISHED_LABELS
) -> SampleSet:
    """All samples of one classifier in one session (timing negatives not yet down-sampled), by label
    rule `labels` (LABEL_RULES)."""
    check_labels(labels)
    n = len(session)
    valid = np.arange(n) >= WINDOW_STEPS - 1  # a full window inside this session
    keys = key_times(session)
    if classifier == "otp":
        starts = np.union1d(keys.episode_start, keys.transfer_start)
        otp = session.codes("handover status").astype(np.int64)
        rows = np.flatnonzero(_rows_before(starts, OTP_STEPS, n) & valid)
        # The label is the OTP in force at the key row: what the operator chose for that primitive.
        # A row's own value can lag behind (it still shows the previous episode's OTP before an
        # episode start in the FACT-style logs), which would teach the network stale targets.
        key_rows = (
            starts[np.minimum(np.searchsorted(starts, rows, side="right"), len(starts) - 1)]
            if len(starts)
            else rows
        )
        labels = otp[key_rows]
        rows, labels, key_rows = rows[labels >= 0], labels[labels >= 0], key_rows[labels >= 0]
        episodes = session.episode[key_rows]
    elif classifier in TIMING_CLASSIFIERS:
        k = keys.of(classifier)
        positive = timing_positives(session, classifier, labels, keys)
        pos_rows = np.flatnonzero(positive & valid)
        neg_rows = np.flatnonzero(~positive & valid)
        rows = np.concatenate([pos_rows, neg_rows])
        labels = np.concatenate([np.full(len(pos_rows), GO), np.full(len(neg_rows), WAIT)])
        pos_episodes = _owner_episode(pos_rows, k, session.episode) if len(k) else session.episode[pos_rows]
        episodes = np.concatenate([pos_episodes, session.episode[neg_rows]])
        order = np.argsort(rows, kind="stable")
        rows, labels, episodes = rows[order], labels[order], episodes[order]
    else:
        classes_of(classifier)  # raises with the list of names
        raise AssertionError
    return SampleSet(
        session=np.full(len(rows), session_index, np.int32),
        row=rows.astype(np.int32),
        label=labels.astype(np.int8),
        episode=episodes.astype(np.int64),
    )


def build_samples(
    sessions: Sequence[FactSession], classifier: str, labels: str = PUBLISHED_LABELS
) -> SampleSet:
    return SampleSet.concat([session_samples(s, i, classifier, labels) for i, s in enumerate(sessions)])


def balance(samples: SampleSet, rng: np.random.Generator) -> SampleSet:
    """Down-sample the negatives ("wait") at random to the number of positives; keeps sample order."""
    pos = np.flatnonzero(samples.label == GO)
    neg = np.flatnonzero(samples.label == WAIT)
    if len(neg) > len(pos):
        neg = rng.choice(neg, size=len(pos), replace=False)
    return samples.take(np.sort(np.concatenate([pos, neg])))


def windows(poses: Sequence[np.ndarray], samples: SampleSet) -> np.ndarray:
    """(n, 5, 100) float32 windows; `poses[i]` is session i's (rows, 100) pose array."""
    out = np.empty((len(samples), WINDOW_STEPS, POSE_DIM), np.float32)
    offsets = np.arange(-(WINDOW_STEPS - 1), 1)
    for s in np.unique(samples.session):
        at = np.flatnonzero(samples.session == s)
        out[at] = poses[s][samples.row[at, None] + offsets]
    return out


# Feature-level permutation: feature 4*i + f comes from keypoint MIRROR_PERMUTATION[i], field f.
_MIRROR_FEATURES = np.array(
    [
        VALUES_PER_KEYPOINT * MIRROR_PERMUTATION[i] + f
        for i in range(NUM_KEYPOINTS)
        for f in range(VALUES_PER_KEYPOINT)
    ]
)
_X_FEATURES = np.arange(0, POSE_DIM, VALUES_PER_KEYPOINT)


def mirror_windows(w: np.ndarray) -> np.ndarray:
    """Left/right mirror image of pose windows (..., 100): swap keypoint pairs and negate x.

    Coordinates are normalised to [-1, 1] around the image centre, so the
    mirror of x is -x. Mirroring twice gives the input back.
    """
    out = w[..., _MIRROR_FEATURES].copy()
    out[..., _X_FEATURES] *= -1
    return out


def oversample_otp(
    w: np.ndarray, labels: np.ndarray, rng: np.random.Generator, mirror: bool = True
) -> tuple[np.ndarray, np.ndarray]:
    """The published OTP augmentation of a TRAINING set.

    LEFT is doubled with samples drawn from a per-feature Gaussian (mean and
    std of every window value over the LEFT samples), then RIGHT gets a
    mirror image of every (doubled) LEFT sample (`mirror=False`: no RIGHT
    sample is made from a LEFT one). Returns new arrays; the originals come
    first in the same order.
    """
    left = w[labels == LEFT]
    if len(left) == 0:
        return w, labels
    mean, std = left.mean(axis=0), left.std(axis=0)
    drawn = rng.normal(mean, std, size=left.shape).astype(w.dtype)
    if not mirror:
        return np.concatenate([w, drawn]), np.concatenate([labels, np.full(len(drawn), LEFT, labels.dtype)])
    all_left = np.concatenate([left, drawn])
    mirrored = mirror_windows(all_left)
    out_w = np.concatenate([w, drawn, mirrored])
    out_labels = np.concatenate(
        [labels, np.full(len(drawn), LEFT, labels.dtype), np.full(len(mirrored), RIGHT, labels.dtype)]
    )
    return out_w, out_labels

"""Cross-validation folds as published: by participant and by episode.

- by participant: sessions are split into 5 contiguous groups in file order
  (4 of 20 sessions per fold);
- by episode: fold n holds the n-th 20 % of each participant's episodes.

Both return one fold number per sample, so train = fold != n, test = fold == n.
"""

from __future__ import annotations

from collections.abc import Sequence
from enum import Enum

import numpy as np

from policy.labels import SampleSet

NUM_FOLDS = 5


class Scheme(str, Enum):
    PARTICIPANT = "participant"
    EPISODE = "episode"


def participant_fold_of_session(num_sessions: int, folds: int = NUM_FOLDS) -> np.ndarray:
    """Fold of each session: contiguous groups in file order (sizes differ by at most one)."""
    if num_sessions < folds:
        raise ValueError(
            f"cross-validation by participant needs at least {folds} sessions, got {num_sessions}"
        )
    fold = np.empty(num_sessions, np.int64)
    for n, group in enumerate(np.array_split(np.arange(num_sessions), folds)):
        fold[group] = n
    return fold


def episode_fifth(
    samples: SampleSet, session_episodes: Sequence[np.ndarray], folds: int = NUM_FOLDS
) -> np.ndarray:
    """For each sample, which n-th fifth of its session's episodes it belongs to (0..folds-1).

    `session_episodes[i]` lists session i's episode numbers (e.g. `np.unique(session.episode)`),
    so every classifier splits a participant's episodes at the same places.
    """
    out = np.zeros(len(samples), np.int64)
    for s in np.unique(samples.session):
        at = np.flatnonzero(samples.session == s)
        episodes = np.asarray(session_episodes[s])
        rank = np.clip(np.searchsorted(episodes, samples.episode[at]), 0, len(episodes) - 1)
        out[at] = (rank * folds) // len(episodes)
    return out


def fold_of(
    samples: SampleSet, scheme: Scheme | str, session_episodes: Sequence[np.ndarray], folds: int = NUM_FOLDS
) -> np.ndarray:
    scheme = Scheme(scheme)
    if scheme is Scheme.PARTICIPANT:
        return participant_fold_of_session(len(session_episodes), folds)[samples.session]
    return episode_fifth(samples, session_episodes, folds)

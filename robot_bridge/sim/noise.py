"""Deterministic noise indexed by frame number, generated lazily in chunks.

Indexing by frame (not by call order) keeps a simulated session identical
whatever the step size the caller uses, and lets a one-hour session run
without holding an hour of noise in memory.
"""

from __future__ import annotations

import numpy as np

_CHUNK = 2048


class NoiseStream:
    """Gaussian (or uniform [0, 1)) noise of `dim` values per frame; Gaussian can be low-pass filtered."""

    def __init__(self, seed: int, stream: int, dim: int, smooth_frames: float = 0.0, uniform: bool = False):
        self._key = (int(seed), int(stream))
        self._dim = dim
        self._uniform = uniform
        self._cache: dict[int, np.ndarray] = {}
        self._kernel: np.ndarray | None = None
        if smooth_frames > 0:
            half = int(np.ceil(3 * smooth_frames))
            taps = np.exp(-0.5 * (np.arange(-half, half + 1) / smooth_frames) ** 2)
            self._kernel = taps / np.sqrt(np.sum(taps**2))  # unit variance after filtering

    def _white(self, chunk: int) -> np.ndarray:
        rng = np.random.default_rng([*self._key, chunk + 1])  # +1: SeedSequence wants non-negative words
        if self._uniform:
            return rng.random((_CHUNK, self._dim))
        return rng.standard_normal((_CHUNK, self._dim))

    def _chunk(self, chunk: int) -> np.ndarray:
        got = self._cache.get(chunk)
        if got is None:
            if self._kernel is None:
                got = self._white(chunk)
            else:
                k = len(self._kernel)
                padded = np.concatenate([self._white(chunk - 1)[-(k - 1) :], self._white(chunk)])
                got = np.stack(
                    [np.convolve(padded[:, d], self._kernel, "valid") for d in range(self._dim)], axis=1
                )
            if len(self._cache) > 8:
                self._cache.pop(next(iter(self._cache)))
            self._cache[chunk] = got
        return got

    def at(self, frame: int) -> np.ndarray:
        """Noise of one frame, shape (dim,)."""
        chunk, offset = divmod(int(frame), _CHUNK)
        return self._chunk(chunk)[offset]

    def at_many(self, frames: np.ndarray) -> np.ndarray:
        """Noise of many frames, shape (len(frames), dim); equal to stacking `at` for each."""
        frames = np.asarray(frames, np.int64)
        if len(frames) == 1:  # the live path: one frame per call, skip the grouping
            return self.at(int(frames[0]))[None, :]
        chunks, offsets = np.divmod(frames, _CHUNK)
        out = np.empty((len(frames), self._dim))
        for chunk in np.unique(chunks):
            mask = chunks == chunk
            out[mask] = self._chunk(int(chunk))[offsets[mask]]
        return out

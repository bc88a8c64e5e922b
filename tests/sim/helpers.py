"""Shared helpers for the simulator tests: a quiet participant and stepping until something happens."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

from robot_bridge.sim.participant import ParticipantProfile
from robot_bridge.sim.world import SimWorld


def profile(**changes) -> ParticipantProfile:
    """A sampled profile with the given traits overridden (e.g. no distractors, a fixed side)."""
    base = ParticipantProfile.sample(np.random.default_rng(4), 0)
    return replace(base, **changes)


def world(seed: int = 0, **changes) -> SimWorld:
    return SimWorld(profile(**changes), seed)


def run_until(w: SimWorld, done: Callable[[], bool], limit_s: float = 400.0, dt: float = 0.05) -> float:
    """Step `w` until `done()`; returns the time it took. Fails the test if it never happens."""
    start = w.t
    while not done():
        if w.t - start > limit_s:
            raise AssertionError(
                f"condition not reached within {limit_s} s (t={w.t:.1f}, phase={w.phase.value})"
            )
        w.step(dt)
    return w.t - start

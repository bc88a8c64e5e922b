"""`ParticipantProfile`: what makes one simulated participant differ from another.

Re-exported by participant.py (the public import path). Sampling follows the
published data where it is known: the teleoperator's OTP choices were 33 % LEFT,
65 % MIDDLE, 2 % RIGHT overall, starting mostly MIDDLE and drifting during the
session; episodes came every 1-3 minutes of an hour-long crafting task.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from policy.fact_schema import Otp

LEFT_THRESHOLD = 0.4  # lateral preference above this: robot-LEFT OTP (participant's right)


@dataclass(frozen=True)
class ParticipantProfile:
    """One participant's traits. Lateral values run from -1 (their left) to +1 (their right)."""

    index: int
    code: str  # file-name style id, e.g. "p01"
    handedness: str  # "right" | "left"
    cue_strength: float  # 0..1 amplitude of their signals (most 0.65-1: clear; a fifth 0.35-0.65: subtle)
    cue_lead_s: float  # the visible cue starts this long before they are ready (cue latency)
    prep_s: float  # crafting winds down this long before they want the robot
    raise_prob: float  # share of episode-start cues that include a raised hand (else a look only)
    work_mean_s: float  # mean crafting time between a transfer and the next need
    transfer_delay_s: float  # their hand comes out this long after the robot arrives (<0: before)
    grasp_scale: float  # multiplies the time to take or give the object
    pref_start: float  # lateral OTP preference at the start of the session (near 0: MIDDLE)
    pref_final: float  # ... and where it drifts to
    pref_drift_mid_s: float  # session time of half the drift
    pref_drift_tau_s: float  # how quickly it drifts there
    distractor_rate_per_min: float  # distractor gestures while crafting
    dropout_rate: float  # share of pose frames with a detector dropout
    pose_rate_hz: float  # pose camera rate, 10-30 Hz
    body_scale: float
    body_offset: tuple[float, float]
    jitter: float  # keypoint noise (normalised units)
    craft_amplitude: float  # how much the hands move while crafting
    smoothing_s: float  # time constant of their movements

    @classmethod
    def sample(cls, rng: np.random.Generator, index: int) -> ParticipantProfile:
        right_handed = rng.random() < 0.88
        if right_handed:
            drifts = rng.random() < 0.5
            final = rng.uniform(0.5, 1.1) if drifts else rng.uniform(-0.15, 0.35)
        else:
            drifts = rng.random() < 0.3
            final = rng.uniform(-0.9, -0.45) if drifts else rng.uniform(-0.25, 0.3)
        return cls(
            index=index,
            code=f"p{index + 1:02d}",
            handedness="right" if right_handed else "left",
            cue_strength=float(rng.uniform(0.65, 1.0) if rng.random() < 0.8 else rng.uniform(0.35, 0.65)),
            cue_lead_s=float(rng.uniform(0.8, 2.3)),
            prep_s=float(rng.uniform(5.5, 7.5)),
            raise_prob=float(rng.uniform(0.15, 0.85)),
            work_mean_s=float(rng.uniform(80.0, 130.0)),
            transfer_delay_s=float(rng.uniform(-1.5, 1.0)),
            grasp_scale=float(rng.uniform(0.8, 1.3)),
            pref_start=float(rng.normal(0.0, 0.08)),
            pref_final=float(final),
            pref_drift_mid_s=float(rng.uniform(600.0, 2200.0)),
            pref_drift_tau_s=float(rng.uniform(120.0, 500.0)),
            distractor_rate_per_min=float(rng.uniform(0.5, 3.0)),
            dropout_rate=float(rng.uniform(0.003, 0.04)),
            pose_rate_hz=float(rng.uniform(10.0, 30.0)),
            body_scale=float(rng.uniform(0.88, 1.12)),
            body_offset=(float(rng.uniform(-0.08, 0.08)), float(rng.uniform(-0.06, 0.06))),
            jitter=float(rng.uniform(0.003, 0.01)),
            craft_amplitude=float(rng.uniform(0.6, 1.4)),
            smoothing_s=float(rng.uniform(0.25, 0.45)),
        )

    @property
    def dominant_hand(self) -> str:
        return "R" if self.handedness == "right" else "L"

    def preference_trend(self, t: float) -> float:
        """The drifting lateral preference at session time `t` (before per-episode noise)."""
        z = (t - self.pref_drift_mid_s) / self.pref_drift_tau_s
        return self.pref_start + (self.pref_final - self.pref_start) / (
            1.0 + math.exp(-max(min(z, 50.0), -50.0))
        )

    def as_dict(self) -> dict:
        out = asdict(self)
        out["body_offset"] = list(self.body_offset)
        return out


def otp_for_lateral(lateral: float) -> Otp:
    """The OTP (robot's view) a participant with this lateral preference wants."""
    if lateral > LEFT_THRESHOLD:
        return Otp.LEFT
    if lateral < -LEFT_THRESHOLD:
        return Otp.RIGHT
    return Otp.MIDDLE

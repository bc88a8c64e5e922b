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
from robot_bridge.sim.population import DEFAULT, Population

LEFT_THRESHOLD = 0.4  # lateral preference above this: robot-LEFT OTP (participant's right)


_POPULATION_FIELDS = (
    "depth",
    "roll_deg",
    "aspect",
    "shoulder_scale",
    "arm_scale",
    "idiosyncratic_cue",
    "idiosyncratic_amplitude",
    "population",
)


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

    # Set by populations other than `default` (robot_bridge.sim.population); defaults leave the body
    # and the camera as the default population draws them.
    depth: float = 0.0  # added to every keypoint's z (camera distance in depth)
    roll_deg: float = 0.0  # camera roll about the body's place in the image
    aspect: float = 1.0  # x stretched by it, y by its inverse
    shoulder_scale: float = 1.0  # shoulder width against the template (arms move with the shoulders)
    arm_scale: float = 1.0  # arm length (elbow, wrist, fingers from the shoulder)
    idiosyncratic_cue: str | None = None  # an extra posture in this participant's start cue
    idiosyncratic_amplitude: float = 0.0
    population: str = "default"

    @classmethod
    def sample(
        cls, rng: np.random.Generator, index: int, population: Population = DEFAULT
    ) -> ParticipantProfile:
        """One participant of `population`. The draws of the default population come first and in
        the same order as before populations existed, so its sessions keep their bytes."""
        p = population
        right_handed = rng.random() < p.right_handed
        if right_handed:
            drifts = rng.random() < 0.5
            final = rng.uniform(0.5, 1.1) if drifts else rng.uniform(-0.15, 0.35)
        else:
            drifts = rng.random() < 0.3
            final = rng.uniform(-0.9, -0.45) if drifts else rng.uniform(-0.25, 0.3)
        fields = dict(
            index=index,
            code=f"p{index + 1:02d}",
            handedness="right" if right_handed else "left",
            cue_strength=float(
                rng.uniform(*p.cue_strength)
                if rng.random() < 1.0 - p.subtle_share
                else rng.uniform(*p.subtle_cue_strength)
            ),
            cue_lead_s=float(rng.uniform(*p.cue_lead_s)),
            prep_s=float(rng.uniform(*p.prep_s)),
            raise_prob=float(rng.uniform(*p.raise_prob)),
            work_mean_s=float(rng.uniform(*p.work_mean_s)),
            transfer_delay_s=float(rng.uniform(*p.transfer_delay_s)),
            grasp_scale=float(rng.uniform(*p.grasp_scale)),
            pref_start=float(rng.normal(0.0, 0.08)),
            pref_final=float(final),
            pref_drift_mid_s=float(rng.uniform(600.0, 2200.0)),
            pref_drift_tau_s=float(rng.uniform(120.0, 500.0)),
            distractor_rate_per_min=float(rng.uniform(*p.distractor_rate_per_min)),
            dropout_rate=float(rng.uniform(*p.dropout_rate)),
            pose_rate_hz=float(rng.uniform(10.0, 30.0)),
            body_scale=float(rng.uniform(*p.body_scale)),
            body_offset=(float(rng.uniform(*p.offset_x)), float(rng.uniform(*p.offset_y))),
            jitter=float(rng.uniform(0.003, 0.01)),
            craft_amplitude=float(rng.uniform(0.6, 1.4)),
            smoothing_s=float(rng.uniform(0.25, 0.45)),
        )
        if p == DEFAULT:
            return cls(**fields)
        idiosyncratic = rng.random() < p.idiosyncratic_share
        cue = str(rng.choice(p.idiosyncratic_cues))
        amplitude = float(rng.uniform(*p.idiosyncratic_amplitude))
        return cls(
            **fields,
            depth=float(rng.uniform(*p.depth)),
            roll_deg=float(rng.uniform(*p.roll_deg)),
            aspect=float(rng.uniform(*p.aspect)),
            shoulder_scale=float(rng.uniform(*p.shoulder_scale)),
            arm_scale=float(rng.uniform(*p.arm_scale)),
            idiosyncratic_cue=cue if idiosyncratic else None,
            idiosyncratic_amplitude=amplitude if idiosyncratic else 0.0,
            population=p.name,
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
        if self.population == "default":  # the default population's truth sidecars keep their bytes
            for name in _POPULATION_FIELDS:
                del out[name]
        return out


def otp_for_lateral(lateral: float) -> Otp:
    """The OTP (robot's view) a participant with this lateral preference wants."""
    if lateral > LEFT_THRESHOLD:
        return Otp.LEFT
    if lateral < -LEFT_THRESHOLD:
        return Otp.RIGHT
    return Otp.MIDDLE

"""The feature rule: how a window of raw pose frames becomes the classifiers' input.

One module for training (policy.dataset, personalise, retrain) and serving
(policy.runner), so both compute exactly the same numbers from the same
frames. A bundle records the rule it was trained with (`feature_rule` in its
manifest; old bundles without it used `raw-v1`) and the runtime applies that
bundle's rule, so an old bundle keeps its old rule.

Rules (windows are (..., steps, 100): 25 keypoints x (x, y, z, confidence)):

- `raw-v1` (the published features): the window as FACT stores it, image
  coordinates normalised to [-1, 1] around the image centre.
- `body-v1`: coordinates relative to the body. Per window, the centre is the
  mean shoulder midpoint and the scale the mean shoulder width (x-y distance)
  over the window's frames in which both shoulders are seen; every seen
  keypoint's (x, y, z) becomes (p - centre) / scale. A keypoint not seen
  (confidence 0) gets coordinates (0, 0, 0), whatever the input carried there
  (zeros as synth writes them, or the last seen values as a live pose stream
  may carry), so a dropped keypoint reads the same in training and serving.
  A window with no frame showing both shoulders (or a shoulder width below
  1e-6) has all coordinates 0; its confidences still say what was seen.
  Confidence is kept as it is. The result does not change when the whole body
  is scaled or moved in the image or in depth (exactly in real numbers; to
  float32 rounding in practice).

Training-time augmentation (`augment_windows`) acts on raw windows before the
rule: a random scale (body size / camera distance), per-axis stretch (camera
aspect), shift (camera placement) and small rotation about the body centre.
Under `body-v1` scale and shift cancel out by construction; rotation and
stretch do not.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from policy.keypoints import KEYPOINT_INDEX, NUM_KEYPOINTS, VALUES_PER_KEYPOINT

RAW_V1 = "raw-v1"
BODY_V1 = "body-v1"
FEATURE_RULES: tuple[str, ...] = (RAW_V1, BODY_V1)
LEGACY_RULE = RAW_V1  # what a bundle without `feature_rule` in its manifest was trained with
OTP_OVERSAMPLING: tuple[str, ...] = ("published", "left", "none")
# published: LEFT doubled with Gaussian draws, then every LEFT mirrored into a RIGHT (the paper's);
# left: only the LEFT doubling (no RIGHT is made from a LEFT); none: the real samples only.

_LS, _RS = KEYPOINT_INDEX["left_shoulder"], KEYPOINT_INDEX["right_shoulder"]
_MIN_SCALE = 1e-6


def check_rule(rule: str) -> str:
    if rule not in FEATURE_RULES:
        raise ValueError(f"unknown feature rule {rule!r}; this code knows {', '.join(FEATURE_RULES)}")
    return rule


def check_oversampling(mode: str | bool) -> str:
    """`mode` by name; True / False are the old switch (published / none)."""
    if mode is True or mode is False:
        return "published" if mode else "none"
    if mode not in OTP_OVERSAMPLING:
        raise ValueError(f"unknown OTP over-sampling {mode!r}; expected one of {', '.join(OTP_OVERSAMPLING)}")
    return mode


def _keypoints(w: np.ndarray) -> np.ndarray:
    return w.reshape(*w.shape[:-1], NUM_KEYPOINTS, VALUES_PER_KEYPOINT)


def body_frame(w: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per window (..., steps, 100): centre (..., 3), scale (...,) and whether the window has a body (...,)."""
    k = _keypoints(np.asarray(w, np.float64))
    both = (k[..., _LS, 3] > 0) & (k[..., _RS, 3] > 0)  # (..., steps)
    mid = 0.5 * (k[..., _LS, :3] + k[..., _RS, :3])
    width = np.sqrt(np.sum((k[..., _LS, :2] - k[..., _RS, :2]) ** 2, axis=-1))
    n = both.sum(axis=-1)
    safe_n = np.maximum(n, 1)
    centre = (mid * both[..., None]).sum(axis=-2) / safe_n[..., None]
    scale = (width * both).sum(axis=-1) / safe_n
    ok = (n > 0) & (scale > _MIN_SCALE)
    return centre, np.where(ok, scale, 1.0), ok


def apply_rule(w: np.ndarray, rule: str) -> np.ndarray:
    """The classifiers' input for raw windows (..., steps, 100); float32, a new array."""
    if check_rule(rule) == RAW_V1:
        return np.array(w, np.float32)
    centre, scale, ok = body_frame(w)
    k = _keypoints(np.array(w, np.float64))
    seen = (k[..., 3] > 0) & ok[..., None, None]
    coords = (k[..., :3] - centre[..., None, None, :]) / scale[..., None, None, None]
    k[..., :3] = np.where(seen[..., None], coords, 0.0)
    return k.reshape(w.shape).astype(np.float32)


@dataclass(frozen=True)
class AugmentConfig:
    """Ranges of the random training-window transforms (uniform in +-range, scale log-uniform)."""

    scale: float = 0.25  # body size / distance: factor in [1/(1+s), 1+s]
    stretch: float = 0.08  # x against y: factor in [1/(1+s), 1+s] on x, its inverse on y
    shift: float = 0.15  # image translation, normalised units
    depth_shift: float = 0.1
    rotation_deg: float = 8.0  # camera roll, about the window's body centre

    def as_dict(self) -> dict:
        return asdict(self)


def augment_windows(
    w: np.ndarray, rng: np.random.Generator, config: AugmentConfig | None = None
) -> np.ndarray:
    """Each raw window (n, steps, 100) transformed at random (one draw per window); only seen keypoints move.

    For TRAINING windows only (never a test fold or the runtime); seeded by `rng`.
    """
    c = config or AugmentConfig()
    n = len(w)
    k = _keypoints(np.array(w, np.float64))
    centre, _, _ = body_frame(w)
    scale = np.exp(rng.uniform(-np.log1p(c.scale), np.log1p(c.scale), n))
    stretch = np.exp(rng.uniform(-np.log1p(c.stretch), np.log1p(c.stretch), n))
    angle = np.deg2rad(rng.uniform(-c.rotation_deg, c.rotation_deg, n))
    shift = np.stack(
        [
            rng.uniform(-c.shift, c.shift, n),
            rng.uniform(-c.shift, c.shift, n),
            rng.uniform(-c.depth_shift, c.depth_shift, n),
        ],
        axis=1,
    )
    rel = k[..., :3] - centre[:, None, None, :]
    cos, sin = np.cos(angle)[:, None, None], np.sin(angle)[:, None, None]
    x, y = rel[..., 0] * stretch[:, None, None], rel[..., 1] / stretch[:, None, None]
    rotated = np.stack([cos * x - sin * y, sin * x + cos * y, rel[..., 2]], axis=-1)
    moved = centre[:, None, None, :] + scale[:, None, None, None] * rotated + shift[:, None, None, :]
    seen = k[..., 3:4] > 0
    k[..., :3] = np.where(seen, moved, k[..., :3])
    return k.reshape(w.shape).astype(np.float32)


MODELS: tuple[str, ...] = ("cnn", "ensemble")  # what `train` fits per classifier (policy.ensemble)


@dataclass(frozen=True)
class FeatureRecipe:
    """How training windows are made (the feature rule, augmentation, OTP over-sampling) and what is
    trained on them: `model` `cnn` (the published network) or `ensemble` (the CNN, the logistic
    baseline and gradient boosting, probabilities averaged; policy.ensemble); `context`: a
    policy.temporal rule whose features the logistic and boosting members get beside the window."""

    rule: str = RAW_V1
    augment: bool = False
    otp_oversampling: str = "published"
    model: str = "cnn"
    context: str | None = None  # a policy.temporal context rule for the ensemble's members, or none

    def __post_init__(self) -> None:
        check_rule(self.rule)
        object.__setattr__(self, "otp_oversampling", check_oversampling(self.otp_oversampling))
        if self.model not in MODELS:
            raise ValueError(f"unknown model {self.model!r}; expected one of {', '.join(MODELS)}")
        if self.context is None:
            return
        from policy.temporal import check_context  # policy.temporal builds on this module

        check_context(self.context, self.rule, self.otp_oversampling)
        if self.model != "ensemble":
            raise ValueError(
                f"temporal context {self.context!r} feeds the ensemble's logistic and boosting members; "
                f"model {self.model!r} has none"
            )

    def as_dict(self) -> dict:
        out = asdict(self)
        out["augment_config"] = AugmentConfig().as_dict() if self.augment else None
        if self.context is None:  # as recipes were recorded before context existed
            del out["context"]
        return out


# The published recipe (preset `paper`) and the default one (preset `fast`), chosen by participant CV
# on the `train` population only (docs/POLICY.md, "Generalisation"): body-v1 and augmentation beat
# raw-v1 and no augmentation, and OTP without over-sampling beat both `left` and `published`.
PUBLISHED_RECIPE = FeatureRecipe(RAW_V1, augment=False, otp_oversampling="published")
DEFAULT_RECIPE = FeatureRecipe(BODY_V1, augment=True, otp_oversampling="none", model="ensemble")


def recipe_for_preset(preset_name: str) -> FeatureRecipe:
    return PUBLISHED_RECIPE if preset_name == "paper" else DEFAULT_RECIPE

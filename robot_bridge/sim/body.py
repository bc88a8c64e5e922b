"""The participant's upper body as seen by the pose camera: a linear blend-shape model.

A pose is `template + sum_c channel_c * shape_c` plus crafting motion, jitter and
dropouts, so one frame costs a single small matrix product (no per-keypoint
Python loops). Coordinates follow the FACT files: image-like, normalised to
[-1, 1]; x grows to the image right, which is the participant's LEFT side
(the camera faces them); y grows downwards; z is depth, negative toward the
camera. Confidence is in [0, 1]; a dropped keypoint has all four values 0.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from policy.keypoints import KEYPOINT_INDEX, NUM_KEYPOINTS
from robot_bridge.sim.noise import NoiseStream


class Ch(IntEnum):
    """Posture channels; the participant model drives them, the body renders them."""

    PITCH = 0  # head up (+) / down at the work (-)
    YAW = 1  # head turned to the participant's left (+), toward the storage desk
    LEAN_X = 2  # upper body shifted toward image +x (participant's left)
    SIT_UP = 3  # torso upright, away from the desk
    RAISE_R = 4  # right hand raised above the shoulder (a call for the robot)
    RAISE_L = 5
    EXT_R = 6  # right hand extended toward the robot
    EXT_L = 7
    EXTLAT_R = 8  # EXT_R times the lateral target (+1 = participant's right = robot's LEFT)
    EXTLAT_L = 9
    WITHDRAW_R = 10  # hand pulled back to the chest after a transfer
    WITHDRAW_L = 11
    SCRATCH_R = 12  # distractors: hand to the head
    SCRATCH_L = 13
    DRINK_R = 14  # hand to the mouth
    DRINK_L = 15
    ASIDE_R = 16  # arm out to the side, low (fetching material)
    ASIDE_L = 17
    CRAFT = 18  # amplitude of the idle crafting hand motion
    GRASP_R = 19  # fingers closed around the object at the gripper
    GRASP_L = 20


NUM_CHANNELS = len(Ch)

_TEMPLATE = {
    "nose": (0.0, -0.50, -0.55),
    "left_eye_inner": (0.025, -0.56, -0.52),
    "left_eye": (0.045, -0.565, -0.52),
    "left_eye_outer": (0.065, -0.565, -0.51),
    "right_eye_inner": (-0.025, -0.56, -0.52),
    "right_eye": (-0.045, -0.565, -0.52),
    "right_eye_outer": (-0.065, -0.565, -0.51),
    "left_ear": (0.10, -0.54, -0.35),
    "right_ear": (-0.10, -0.54, -0.35),
    "mouth_left": (0.03, -0.44, -0.50),
    "mouth_right": (-0.03, -0.44, -0.50),
    "left_shoulder": (0.24, -0.22, -0.15),
    "right_shoulder": (-0.24, -0.22, -0.15),
    "left_elbow": (0.30, 0.10, -0.10),
    "right_elbow": (-0.30, 0.10, -0.10),
    "left_wrist": (0.16, 0.30, -0.40),
    "right_wrist": (-0.16, 0.30, -0.40),
    "left_pinky": (0.14, 0.35, -0.42),
    "right_pinky": (-0.14, 0.35, -0.42),
    "left_index": (0.12, 0.36, -0.45),
    "right_index": (-0.12, 0.36, -0.45),
    "left_thumb": (0.11, 0.32, -0.44),
    "right_thumb": (-0.11, 0.32, -0.44),
    "left_hip": (0.15, 0.55, 0.0),
    "right_hip": (-0.15, 0.55, 0.0),
}
TEMPLATE = np.array([_TEMPLATE[name] for name in KEYPOINT_INDEX], np.float64)

HEAD = slice(0, 11)  # nose, eyes, ears, mouth: the first 11 keypoints
assert all(
    i < 11
    for n, i in KEYPOINT_INDEX.items()
    if n.split("_")[0] in ("nose", "mouth") or "eye" in n or "ear" in n
)
_FINGERS = ("pinky", "index", "thumb")

# How visible each keypoint usually is: the desk hides the hips, hands blur.
_BASE_CONFIDENCE = np.array(
    [0.99] * 7 + [0.92, 0.92, 0.98, 0.98, 0.98, 0.98, 0.93, 0.93, 0.88, 0.88] + [0.82] * 6 + [0.45, 0.45]
)


def _side(hand: str) -> tuple[str, float]:
    """Keypoint prefix and the image-x sign of a hand ('R' = the participant's right, image -x)."""
    return ("right", -1.0) if hand == "R" else ("left", 1.0)


def _arm_shape(
    hand: str,
    elbow: tuple[float, float, float],
    wrist: tuple[float, float, float],
    finger_extra: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> np.ndarray:
    """Offsets moving one arm; x components are given for the LEFT hand and mirrored for the right."""
    prefix, sign = _side(hand)
    shape = np.zeros((NUM_KEYPOINTS, 3))
    mirror = np.array([sign, 1.0, 1.0])
    shape[KEYPOINT_INDEX[f"{prefix}_elbow"]] = np.array(elbow) * mirror
    shape[KEYPOINT_INDEX[f"{prefix}_wrist"]] = np.array(wrist) * mirror
    for finger in _FINGERS:
        shape[KEYPOINT_INDEX[f"{prefix}_{finger}"]] = (np.array(wrist) + finger_extra) * mirror
    return shape


def _head_shape(
    nose: tuple[float, float, float],
    eyes: tuple[float, float, float],
    ears: tuple[float, float, float],
    mouth: tuple[float, float, float],
) -> np.ndarray:
    shape = np.zeros((NUM_KEYPOINTS, 3))
    for name, i in KEYPOINT_INDEX.items():
        if name == "nose":
            shape[i] = nose
        elif "eye" in name:
            shape[i] = eyes
        elif name.endswith("ear"):
            shape[i] = ears
        elif name.startswith("mouth"):
            shape[i] = mouth
    return shape


def _lean_shape() -> np.ndarray:
    """Leaning toward image +x: the head moves most, the hips not at all, the shoulders tilt."""
    weights = {
        "shoulder": 0.07,
        "elbow": 0.05,
        "wrist": 0.03,
        "pinky": 0.03,
        "index": 0.03,
        "thumb": 0.03,
        "hip": 0.0,
    }
    shape = np.zeros((NUM_KEYPOINTS, 3))
    for name, i in KEYPOINT_INDEX.items():
        part = name.split("_")[-1]
        shape[i, 0] = 0.14 if i < HEAD.stop else weights.get(part, 0.0)
    shape[KEYPOINT_INDEX["left_shoulder"], 1] = 0.04  # the shoulder on the leaning side drops
    shape[KEYPOINT_INDEX["right_shoulder"], 1] = -0.04
    return shape


def _sit_up_shape() -> np.ndarray:
    shape = np.zeros((NUM_KEYPOINTS, 3))
    for name, i in KEYPOINT_INDEX.items():
        if i < HEAD.stop:
            shape[i] = (0.0, -0.05, 0.06)
        elif "shoulder" in name:
            shape[i] = (0.0, -0.03, 0.05)
        elif "elbow" in name:
            shape[i] = (0.0, -0.02, 0.02)
    return shape


def _lateral_shape(hand: str) -> np.ndarray:
    """Per unit of lateral target: the extended hand moves toward the participant's right (image -x)."""
    prefix, _ = _side(hand)
    shape = np.zeros((NUM_KEYPOINTS, 3))
    for part, dx in (
        ("shoulder", -0.03),
        ("elbow", -0.22),
        ("wrist", -0.45),
        *((f, -0.47) for f in _FINGERS),
    ):
        shape[KEYPOINT_INDEX[f"{prefix}_{part}"], 0] = dx
    return shape


def _grasp_shape(hand: str) -> np.ndarray:
    """Fingers curl toward the palm and the wrist turns a little."""
    prefix, sign = _side(hand)
    shape = np.zeros((NUM_KEYPOINTS, 3))
    for finger, offset in (
        ("index", (-0.03, 0.05, 0.03)),
        ("pinky", (-0.01, 0.04, 0.03)),
        ("thumb", (0.03, 0.02, 0.0)),
    ):
        shape[KEYPOINT_INDEX[f"{prefix}_{finger}"]] = np.array(offset) * np.array([sign, 1.0, 1.0])
    return shape


def _build_shapes() -> np.ndarray:
    shapes = np.zeros((NUM_CHANNELS, NUM_KEYPOINTS, 3))
    shapes[Ch.PITCH] = _head_shape(
        (0.0, -0.08, 0.02), (0.0, -0.07, 0.02), (0.0, -0.02, 0.0), (0.0, -0.06, 0.02)
    )
    shapes[Ch.YAW] = _head_shape((0.07, 0.0, 0.0), (0.06, 0.0, 0.0), (0.02, 0.0, 0.03), (0.055, 0.0, 0.0))
    shapes[Ch.LEAN_X] = _lean_shape()
    shapes[Ch.SIT_UP] = _sit_up_shape()
    for hand in ("R", "L"):
        shapes[Ch[f"RAISE_{hand}"]] = _arm_shape(
            hand, (0.06, -0.36, -0.05), (0.14, -0.85, -0.05), (0.0, -0.07, 0.0)
        )
        shapes[Ch[f"EXT_{hand}"]] = _arm_shape(
            hand, (-0.08, -0.10, -0.20), (-0.16, -0.17, -0.36), (0.0, -0.02, -0.06)
        )
        shapes[Ch[f"EXTLAT_{hand}"]] = _lateral_shape(hand)
        shapes[Ch[f"WITHDRAW_{hand}"]] = _arm_shape(hand, (-0.02, -0.05, 0.05), (-0.08, -0.25, 0.15))
        shapes[Ch[f"SCRATCH_{hand}"]] = _arm_shape(
            hand, (0.12, -0.22, 0.0), (-0.04, -0.80, 0.05), (0.0, -0.05, 0.0)
        )
        shapes[Ch[f"DRINK_{hand}"]] = _arm_shape(hand, (0.0, -0.25, -0.15), (-0.13, -0.72, -0.20))
        shapes[Ch[f"ASIDE_{hand}"]] = _arm_shape(
            hand, (0.20, 0.02, -0.05), (0.45, 0.05, -0.10), (0.04, 0.02, 0.0)
        )
        shapes[Ch[f"GRASP_{hand}"]] = _grasp_shape(hand)
    return shapes.reshape(NUM_CHANNELS, NUM_KEYPOINTS * 3)


SHAPES = _build_shapes()


def _craft_basis() -> np.ndarray:
    """Six crafting-noise dimensions (left hand x, y, z; right hand x, y, z) -> keypoint offsets."""
    basis = np.zeros((6, NUM_KEYPOINTS, 3))
    for k, prefix in enumerate(("left", "right")):
        for axis, scale in enumerate((0.05, 0.035, 0.04)):
            row = basis[3 * k + axis]
            row[KEYPOINT_INDEX[f"{prefix}_elbow"], axis] = 0.4 * scale
            row[KEYPOINT_INDEX[f"{prefix}_wrist"], axis] = scale
            for finger in _FINGERS:
                row[KEYPOINT_INDEX[f"{prefix}_{finger}"], axis] = 1.1 * scale
    return basis.reshape(6, NUM_KEYPOINTS * 3)


CRAFT_BASIS = _craft_basis()
_HAND_GROUPS = [
    [KEYPOINT_INDEX[f"{prefix}_{part}"] for part in ("wrist", *_FINGERS)] for prefix in ("left", "right")
]
_HIPS = [KEYPOINT_INDEX["left_hip"], KEYPOINT_INDEX["right_hip"]]


_ARMS = [
    (
        KEYPOINT_INDEX[f"{prefix}_shoulder"],
        [KEYPOINT_INDEX[f"{prefix}_{part}"] for part in ("elbow", "wrist", *_FINGERS)],
    )
    for prefix in ("left", "right")
]


def _reproportion(xyz: np.ndarray, shoulder_scale: float, arm_scale: float) -> None:
    """Other body proportions, in place on (n, 25, 3) body frames: shoulders wider or narrower about the
    body's midline (the arms move with them), arms longer or shorter from the shoulder."""
    for shoulder, chain in _ARMS:
        old = xyz[:, shoulder, :].copy()
        xyz[:, shoulder, 0] *= shoulder_scale
        rel = xyz[:, chain, :] - old[:, None, :]
        xyz[:, chain, :] = xyz[:, shoulder, None, :] + arm_scale * rel


class BodyRenderer:
    """Renders posture channels into a (25, 4) keypoint frame for one participant.

    `frame` is the pose camera's frame number: all noise (crafting motion, jitter,
    dropouts) is a function of it, so the same frame always renders the same way.
    """

    def __init__(
        self,
        seed: int,
        scale: float,
        offset: tuple[float, float],
        jitter: float,
        craft_amplitude: float,
        dropout_rate: float,
        pose_rate_hz: float,
        *,
        depth: float = 0.0,
        roll_deg: float = 0.0,
        aspect: float = 1.0,
        shoulder_scale: float = 1.0,
        arm_scale: float = 1.0,
    ):
        self._scale = scale
        self._offset = np.array([offset[0], offset[1], depth])
        # Camera roll and aspect as one 2x2 map of image (x, y) about the body's place; None = identity
        # (the default population's frames keep their bytes).
        c, sn = np.cos(np.deg2rad(roll_deg)), np.sin(np.deg2rad(roll_deg))
        camera = np.array([[c, -sn], [sn, c]]) @ np.diag([aspect, 1.0 / aspect])
        self._camera = None if roll_deg == 0.0 and aspect == 1.0 else camera
        self._proportions = (
            None if shoulder_scale == 1.0 and arm_scale == 1.0 else (shoulder_scale, arm_scale)
        )
        self._jitter = jitter
        self._craft_amplitude = craft_amplitude
        self._dropout_rate = dropout_rate
        self._craft = NoiseStream(seed, 1, 6, smooth_frames=0.6 * pose_rate_hz)
        self._head = NoiseStream(seed, 2, 2, smooth_frames=1.0 * pose_rate_hz)
        self._jitter_noise = NoiseStream(seed, 3, NUM_KEYPOINTS * 4)
        self._dropouts = NoiseStream(seed, 4, 2, uniform=True)

    def render(self, channels: np.ndarray, frame: int) -> np.ndarray:
        """One frame (25, 4) from the current channels."""
        return self.render_many(channels[None, :], np.array([frame]))[0]

    def render_many(self, channels: np.ndarray, frames: np.ndarray) -> np.ndarray:
        """Frames (n, 25, 4) from channels (n, NUM_CHANNELS) at camera frame numbers (n,)."""
        n = len(frames)
        offsets = channels @ SHAPES
        craft = self._craft.at_many(frames) @ CRAFT_BASIS
        offsets += (channels[:, Ch.CRAFT, None] * self._craft_amplitude) * craft
        jitter = self._jitter_noise.at_many(frames)
        xyz = (TEMPLATE.reshape(1, -1) + offsets + self._jitter * jitter[:, :75]).reshape(n, NUM_KEYPOINTS, 3)
        head = self._head.at_many(frames)
        xyz[:, HEAD, 0] += 0.012 * head[:, :1]
        xyz[:, HEAD, 1] += 0.010 * head[:, 1:]
        if self._proportions is not None:
            _reproportion(xyz, *self._proportions)
        if self._camera is not None:
            xyz[:, :, :2] = xyz[:, :, :2] @ self._camera.T
        out = np.empty((n, NUM_KEYPOINTS, 4))
        np.clip(xyz * self._scale + self._offset, -1.0, 1.0, out=out[:, :, :3])
        np.clip(_BASE_CONFIDENCE + 0.03 * jitter[:, 75:], 0.0, 1.0, out=out[:, :, 3])
        self._drop(out, frames)
        return out

    def _drop(self, out: np.ndarray, frames: np.ndarray) -> None:
        """Detector dropouts in bursts of three frames: a hand, the hips, or the whole person."""
        draws = self._dropouts.at_many(frames // 3)
        chance, which = draws[:, 0], draws[:, 1]
        dropped = chance < self._dropout_rate
        if not dropped.any():
            return
        out[dropped & (which < 0.25)] = 0.0
        out[np.ix_(dropped & (which >= 0.25) & (which < 0.55), _HIPS)] = 0.0
        hand = np.floor(which * 100).astype(np.int64) % 2
        for side in (0, 1):
            rows = dropped & (which >= 0.55) & (hand == side)
            out[np.ix_(rows, _HAND_GROUPS[side])] = 0.0

"""The Fetch in the viser scene: arm kinematics from the gripper pose, and two renderers.

FACT logs only the base pose and the gripper pose (base frame), not joint
angles, so the arm is solved here: shoulder pan toward the wrist, then a planar
two-link (shoulder lift, elbow flex) solution with the elbow up, and the wrist
flex that points the gripper where the log says. Link offsets are those of
ROS `fetch_description`. Both renderers use the same solution:

- `PrimitiveFetch`: built from viser primitives (round base, torso column,
  lift, head with camera, arm links, two-finger gripper): no files needed.
- `UrdfFetch`: a user-supplied URDF (ROS `fetch_description`) through
  `viser.extras.ViserUrdf`; needs `yourdfpy`, which is optional.

Every node is created once; updates only move them (no scene growth).
"""

from __future__ import annotations

import logging
import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import numpy as np
import viser
from viser import transforms as tf

from robot_bridge.lab import Pose7

log = logging.getLogger(__name__)

# fetch_description offsets (m), base frame with the torso lift at 0.
TORSO_LIFT_MAX = 0.386
SHOULDER_PAN_AXIS = np.array([0.03265, 0.0, 0.72601])  # torso_lift_link + shoulder_pan_joint origin
SHOULDER_LIFT_OFFSET = 0.117  # pan joint -> lift joint, along the pan direction
SHOULDER_LIFT_HEIGHT = 0.06
UPPER_ARM = 0.219 + 0.133  # shoulder lift -> elbow flex
FOREARM = 0.197 + 0.1245  # elbow flex -> wrist flex
WRIST_TO_GRIPPER = 0.1385 + 0.16645  # wrist flex -> gripper frame
SHOULDER_PAN_LIMIT = 1.6056
HEAD_PAN_AXIS = np.array([-0.03375, 0.0, 0.98043])  # torso_lift_link + head_pan_joint origin
HEAD_TILT_OFFSET = np.array([0.14253, 0.0, 0.058])
DEFAULT_TORSO_LIFT = 0.10  # puts the shoulder at the height of the OTP goals (0.9 m)

_Z = np.array([0.0, 0.0, 1.0])


def quat_wxyz_from_xyzw(q: tuple[float, float, float, float]) -> np.ndarray:
    """FACT quaternions are (qx, qy, qz, qw); viser wants (w, x, y, z), normalised (a zero one: identity)."""
    xyzw = np.asarray(q, dtype=float)
    if float(np.linalg.norm(xyzw)) <= 1e-9:
        return tf.SO3.identity().wxyz
    return tf.SO3.from_quaternion_xyzw(xyzw).normalize().wxyz


def quat_yaw(theta: float) -> np.ndarray:
    return tf.SO3.from_z_radians(theta).wxyz


def quat_z_to(direction: np.ndarray) -> np.ndarray:
    """Rotation taking +z onto `direction` (how viser's cylinders are oriented)."""
    d = direction / max(float(np.linalg.norm(direction)), 1e-9)
    axis = np.cross(_Z, d)
    s = float(np.linalg.norm(axis))
    c = float(np.dot(_Z, d))
    if s < 1e-9:
        return np.array([1.0, 0.0, 0.0, 0.0]) if c > 0 else np.array([0.0, 1.0, 0.0, 0.0])
    return tf.SO3.exp(axis / s * math.atan2(s, c)).wxyz


def rotate(wxyz: np.ndarray, v: np.ndarray) -> np.ndarray:
    return tf.SO3(wxyz=np.asarray(wxyz, dtype=float)) @ v


@dataclass(frozen=True)
class ArmSolution:
    """Joint angles (fetch_description names and signs) and link points in the base frame."""

    torso_lift: float
    shoulder_pan: float
    shoulder_lift: float
    elbow_flex: float
    wrist_flex: float
    head_pan: float
    head_tilt: float
    shoulder: np.ndarray
    elbow: np.ndarray
    wrist: np.ndarray
    gripper: np.ndarray
    gripper_wxyz: np.ndarray


def solve_arm(gripper: Pose7, look_at: np.ndarray, torso_lift: float = DEFAULT_TORSO_LIFT) -> ArmSolution:
    """Arm joints that put the gripper at `gripper` (base frame), head looking at `look_at`."""
    lift = min(max(float(torso_lift), 0.0), TORSO_LIFT_MAX)
    g = np.array(gripper[:3], dtype=float)
    g_wxyz = quat_wxyz_from_xyzw(tuple(gripper[3:7]))  # type: ignore[arg-type]
    wrist = g - rotate(g_wxyz, np.array([WRIST_TO_GRIPPER, 0.0, 0.0]))

    pan_axis = SHOULDER_PAN_AXIS + np.array([0.0, 0.0, lift])
    to_wrist = wrist - pan_axis
    pan = math.atan2(to_wrist[1], to_wrist[0]) if np.hypot(to_wrist[0], to_wrist[1]) > 1e-6 else 0.0
    pan = min(max(pan, -SHOULDER_PAN_LIMIT), SHOULDER_PAN_LIMIT)  # the tuck lies behind the shoulder
    forward = np.array([math.cos(pan), math.sin(pan), 0.0])
    shoulder = pan_axis + forward * SHOULDER_LIFT_OFFSET + _Z * SHOULDER_LIFT_HEIGHT

    rel = wrist - shoulder
    h = float(np.dot(rel, forward))
    v = float(rel[2])
    d = min(max(math.hypot(h, v), abs(UPPER_ARM - FOREARM) + 1e-4), UPPER_ARM + FOREARM - 1e-6)
    cos_inner = (UPPER_ARM**2 + d**2 - FOREARM**2) / (2 * UPPER_ARM * d)
    elevation = math.atan2(v, h) + math.acos(min(max(cos_inner, -1.0), 1.0))  # elbow up
    elbow = shoulder + UPPER_ARM * (math.cos(elevation) * forward + math.sin(elevation) * _Z)
    fore = wrist - elbow
    fore_elevation = math.atan2(fore[2], float(np.dot(fore, forward)))
    grip_dir = g - wrist
    grip_elevation = math.atan2(grip_dir[2], float(np.dot(grip_dir, forward)))

    head_tilt_axis = HEAD_PAN_AXIS + np.array([0.0, 0.0, lift]) + HEAD_TILT_OFFSET
    look = np.asarray(look_at, dtype=float) - head_tilt_axis
    head_pan = math.atan2(look[1], look[0])
    head_tilt = math.atan2(-look[2], math.hypot(look[0], look[1]))  # positive tilts down

    return ArmSolution(
        torso_lift=lift,
        shoulder_pan=pan,
        shoulder_lift=-elevation,  # +y rotation pitches the arm down
        elbow_flex=elevation - fore_elevation,
        wrist_flex=fore_elevation - grip_elevation,
        head_pan=head_pan,
        head_tilt=head_tilt,
        shoulder=shoulder,
        elbow=elbow,
        wrist=wrist,
        gripper=g,
        gripper_wxyz=g_wxyz,
    )


class FetchView(Protocol):
    def update(self, arm: ArmSolution) -> None: ...


# Colours close to the real robot's: white-grey shells, dark joints and bands.
SHELL = (225, 226, 230)
SILVER = (180, 184, 190)
DARK = (55, 58, 66)
ACCENT = (40, 110, 200)


class PrimitiveFetch:
    """A Fetch drawn with viser primitives under `root` (the base frame node)."""

    def __init__(self, scene: viser.SceneApi, root: str):
        add = scene
        self._root = root
        # Round base: white shell with a dark bumper band, like the real one.
        add.add_cylinder(f"{root}/base", radius=0.28, height=0.30, color=SHELL, position=(0, 0, 0.18))
        add.add_cylinder(f"{root}/bumper", radius=0.285, height=0.06, color=DARK, position=(0, 0, 0.06))
        add.add_box(
            f"{root}/base_top", color=SILVER, dimensions=(0.30, 0.36, 0.04), position=(-0.05, 0, 0.35)
        )
        # Fixed torso column and the lift that slides in it.
        add.add_box(
            f"{root}/torso_column", color=SILVER, dimensions=(0.22, 0.26, 0.72), position=(-0.09, 0, 0.72)
        )
        self._lift = add.add_box(
            f"{root}/torso_lift", color=SHELL, dimensions=(0.24, 0.30, 0.30), position=(-0.07, 0, 0.90)
        )
        self._pan_link = add.add_box(
            f"{root}/shoulder_pan_link", color=DARK, dimensions=(0.14, 0.14, 0.10), position=(0, 0, 0)
        )
        # Head: pan frame, tilt frame holding the shell and the camera visor.
        self._head = add.add_frame(f"{root}/head", show_axes=False)
        add.add_box(f"{root}/head/shell", color=SHELL, dimensions=(0.22, 0.30, 0.16), position=(-0.02, 0, 0))
        add.add_box(
            f"{root}/head/visor", color=(20, 22, 28), dimensions=(0.03, 0.24, 0.07), position=(0.095, 0, 0.0)
        )
        for side, y in (("left", 0.06), ("right", -0.06)):
            add.add_cylinder(
                f"{root}/head/camera_{side}",
                radius=0.018,
                height=0.02,
                color=ACCENT,
                position=(0.112, y, 0.0),
                wxyz=quat_z_to(np.array([1.0, 0.0, 0.0])),
            )
        # Arm links as cylinders between solved points, joints as dark spheres.
        self._upper = add.add_cylinder(f"{root}/upper_arm", radius=0.055, height=UPPER_ARM, color=SHELL)
        self._fore = add.add_cylinder(f"{root}/forearm", radius=0.05, height=FOREARM, color=SHELL)
        self._wrist_link = add.add_cylinder(
            f"{root}/wrist_link", radius=0.045, height=WRIST_TO_GRIPPER, color=SILVER
        )
        self._joints = {
            name: add.add_icosphere(f"{root}/{name}_joint", radius=0.062, color=DARK, subdivisions=2)
            for name in ("shoulder", "elbow", "wrist")
        }
        # Gripper frame at the logged gripper pose: palm and two fingers along +x.
        self._gripper = add.add_frame(f"{root}/gripper", show_axes=False)
        add.add_box(f"{root}/gripper/palm", color=DARK, dimensions=(0.06, 0.13, 0.07), position=(-0.05, 0, 0))
        for side, y in (("left", 0.045), ("right", -0.045)):
            add.add_box(
                f"{root}/gripper/finger_{side}",
                color=ACCENT,
                dimensions=(0.07, 0.015, 0.05),
                position=(0.0, y, 0),
            )

    @staticmethod
    def _span(handle: viser.CylinderHandle, a: np.ndarray, b: np.ndarray) -> None:
        d = b - a
        handle.position = tuple((a + b) / 2)
        handle.wxyz = tuple(quat_z_to(d))
        handle.height = max(float(np.linalg.norm(d)), 1e-3)

    def update(self, arm: ArmSolution) -> None:
        self._lift.position = (-0.07, 0.0, 0.90 + arm.torso_lift)
        pan_axis = SHOULDER_PAN_AXIS + np.array([0.0, 0.0, arm.torso_lift])
        self._pan_link.position = tuple(
            pan_axis + np.array([0.04 * math.cos(arm.shoulder_pan), 0.04 * math.sin(arm.shoulder_pan), 0.0])
        )
        self._pan_link.wxyz = tuple(quat_yaw(arm.shoulder_pan))
        tilt_axis = HEAD_PAN_AXIS + np.array([0.0, 0.0, arm.torso_lift]) + HEAD_TILT_OFFSET
        self._head.position = tuple(tilt_axis)
        self._head.wxyz = tuple(
            (tf.SO3.from_z_radians(arm.head_pan) @ tf.SO3.from_y_radians(arm.head_tilt)).wxyz
        )
        self._span(self._upper, arm.shoulder, arm.elbow)
        self._span(self._fore, arm.elbow, arm.wrist)
        self._span(self._wrist_link, arm.wrist, arm.gripper)
        for name, point in (("shoulder", arm.shoulder), ("elbow", arm.elbow), ("wrist", arm.wrist)):
            self._joints[name].position = tuple(point)
        self._gripper.position = tuple(arm.gripper)
        self._gripper.wxyz = tuple(arm.gripper_wxyz)


class UrdfFetch:
    """A URDF Fetch (e.g. ROS `fetch_description`) with its meshes, posed from the arm solution."""

    def __init__(self, server: viser.ViserServer, root: str, urdf_path: Path):
        try:
            import yourdfpy  # noqa: F401  (optional: only for real meshes)
            from viser.extras import ViserUrdf
        except ImportError as exc:
            raise RuntimeError(f"a URDF Fetch needs the optional package yourdfpy ({exc})") from exc
        if not urdf_path.is_file():
            raise RuntimeError(f"URDF file {urdf_path} does not exist")
        self._urdf = ViserUrdf(server, urdf_path, root_node_name=f"{root}/urdf")
        self._names = self._urdf.get_actuated_joint_names()

    def update(self, arm: ArmSolution) -> None:
        values = {
            "torso_lift_joint": arm.torso_lift,
            "head_pan_joint": arm.head_pan,
            "head_tilt_joint": arm.head_tilt,
            "shoulder_pan_joint": arm.shoulder_pan,
            "shoulder_lift_joint": arm.shoulder_lift,
            "elbow_flex_joint": arm.elbow_flex,
            "wrist_flex_joint": arm.wrist_flex,
        }
        self._urdf.update_cfg(np.array([values.get(name, 0.0) for name in self._names]))


def build_fetch(
    server: viser.ViserServer, root: str, urdf_path: Path | None, mjcf: bool = True
) -> tuple[FetchView, str]:
    """The user's URDF Fetch when one is given and usable, else the real Fetch from the gymnasium-robotics
    wheel's MJCF and meshes when that is installed (server/scene_mjcf.py), else the primitive one;
    returns (view, kind): "urdf", "mjcf" or "primitive"."""
    if urdf_path is not None:
        try:
            return UrdfFetch(server, root, urdf_path), "urdf"
        except RuntimeError as exc:
            # A bad URDF must not take the console down: show another Fetch and say why.
            log.warning("3D view: %s; showing the built-in Fetch", exc)
    if mjcf:
        from server.scene_mjcf import MjcfFetch, find_fetch_assets

        assets = find_fetch_assets()
        if assets is None:
            log.info("3D view: gymnasium-robotics is not installed; showing the simplified Fetch")
        else:
            try:
                return MjcfFetch(server.scene, root, assets), "mjcf"
            except (OSError, ValueError, ET.ParseError) as exc:
                log.warning(
                    "3D view: the gymnasium-robotics Fetch in %s is unusable (%s); showing the simplified Fetch",
                    assets,
                    exc,
                )
    return PrimitiveFetch(server.scene, root), "primitive"

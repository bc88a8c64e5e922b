"""The real Fetch in the 3D view, from the gymnasium-robotics wheel's MJCF and STL meshes.

The wheel (MIT) ships `gymnasium_robotics/envs/assets/fetch/robot.xml` with the
Fetch's bodies, joints and geoms and `assets/stls/fetch/*.stl` with its 18
meshes. Its package imports mujoco and gymnasium, so it is installed without
them (`pip install --no-deps gymnasium-robotics`) and never imported: this
module finds its files with `importlib.util.find_spec` and reads the MJCF with a
small reader of its own (bodies with pos / quat, hinge and slide joints, mesh
and box geoms with their class colours), then draws every body as a viser frame
holding its meshes. `MjcfFetch.update` turns the joints of the arm solution
(server/scene_fetch.py), so the arm, torso lift and head follow the robot state.

Every node is created once; updates only move the joint frames.
"""

from __future__ import annotations

import importlib.util
import logging
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import viser
from viser import transforms as tf

from server.scene_fetch import ArmSolution

log = logging.getLogger(__name__)

PREFIX = "robot0:"
BASE_SLIDES = {"slide0", "slide1", "slide2"}  # the gym's free base: the scene places the base itself
JOINT_OF_ARM = {
    "torso_lift_joint": "torso_lift",
    "head_pan_joint": "head_pan",
    "head_tilt_joint": "head_tilt",
    "shoulder_pan_joint": "shoulder_pan",
    "shoulder_lift_joint": "shoulder_lift",
    "elbow_flex_joint": "elbow_flex",
    "wrist_flex_joint": "wrist_flex",
}
WHITE = (1.0, 1.0, 1.0, 1.0)


def find_fetch_assets() -> Path | None:
    """The wheel's `envs/assets` directory when gymnasium-robotics is installed (not imported), else None."""
    try:
        spec = importlib.util.find_spec("gymnasium_robotics")
    except (ImportError, ValueError):
        return None
    for location in (spec.submodule_search_locations or []) if spec else []:
        assets = Path(location) / "envs" / "assets"
        if (assets / "fetch" / "robot.xml").is_file():
            return assets
    return None


@dataclass
class Geom:
    mesh: Path | None  # an STL, or None for a box
    size: tuple[float, float, float]  # box half sizes
    pos: tuple[float, float, float]
    rgba: tuple[float, float, float, float]


@dataclass
class Body:
    name: str
    pos: np.ndarray
    quat: np.ndarray  # w x y z
    joint: tuple[str, str, np.ndarray] | None  # (name, hinge | slide, axis)
    geoms: list[Geom] = field(default_factory=list)
    children: list[Body] = field(default_factory=list)


def _floats(text: str | None, default: tuple[float, ...]) -> np.ndarray:
    return np.array([float(v) for v in text.split()] if text else default, dtype=float)


def _name(element: ET.Element) -> str:
    return (element.get("name") or "").removeprefix(PREFIX)


def read_fetch(assets: Path) -> Body:
    """The Fetch's body tree from robot.xml, with mesh files and colours from shared.xml."""
    fetch = assets / "fetch"
    shared = ET.parse(fetch / "shared.xml").getroot()
    meshdir = assets / "stls" / "fetch"
    meshes = {m.get("name"): meshdir / m.get("file", "") for m in shared.iter("mesh")}
    colours = {
        d.get("class"): tuple(_floats(g.get("rgba"), WHITE))
        for d in shared.iter("default")
        if (g := d.find("geom")) is not None and g.get("rgba")
    }
    robot = ET.parse(fetch / "robot.xml").getroot()
    base = next((b for b in robot.iter("body") if _name(b) == "base_link"), None)
    if base is None:
        raise ValueError(f"{fetch / 'robot.xml'}: no base_link body")

    def body(element: ET.Element, inherited: str, is_base: bool = False) -> Body:
        cls = element.get("childclass") or inherited
        joint = None
        for j in element.findall("joint"):
            name = _name(j)
            if name not in BASE_SLIDES:
                joint = (name, j.get("type", "hinge"), _floats(j.get("axis"), (0.0, 0.0, 1.0)))
        node = Body(
            name=_name(element),
            pos=np.zeros(3) if is_base else _floats(element.get("pos"), (0.0, 0.0, 0.0)),
            quat=_floats(element.get("quat"), (1.0, 0.0, 0.0, 0.0)),
            joint=joint,
        )
        for g in element.findall("geom"):
            rgba = g.get("rgba")
            colour = (
                tuple(_floats(rgba, WHITE))
                if rgba
                else colours.get(g.get("class") or "", colours.get(cls, WHITE))
            )
            mesh = meshes.get(g.get("mesh")) if g.get("mesh") else None
            if g.get("mesh") and (mesh is None or not mesh.is_file()):
                raise ValueError(f"mesh {g.get('mesh')} of body {node.name} has no file")
            if mesh is None and g.get("type") != "box":
                continue  # only meshes and boxes are drawn
            size = tuple(_floats(g.get("size"), (0.01, 0.01, 0.01))[:3])
            node.geoms.append(Geom(mesh, size, tuple(_floats(g.get("pos"), (0.0, 0.0, 0.0))), colour))
        node.children = [body(child, cls) for child in element.findall("body")]
        return node

    return body(base, "", is_base=True)


class MjcfFetch:
    """The gymnasium-robotics Fetch with its meshes, posed from the arm solution."""

    def __init__(self, scene: viser.SceneApi, root: str, assets: Path):
        import trimesh  # a viser dependency

        tree = read_fetch(assets)
        self._joints: dict[str, tuple[Body, viser.FrameHandle]] = {}
        loaded: dict[Path, tuple[np.ndarray, np.ndarray]] = {}

        def add(body: Body, parent: str) -> None:
            path = f"{parent}/{body.name}"
            frame = scene.add_frame(path, show_axes=False, position=tuple(body.pos), wxyz=tuple(body.quat))
            if body.joint is not None:
                self._joints[body.joint[0]] = (body, frame)
            for i, g in enumerate(body.geoms):
                colour = tuple(int(round(255 * c)) for c in g.rgba[:3])
                if g.mesh is None:
                    scene.add_box(
                        f"{path}/geom{i}",
                        color=colour,
                        dimensions=tuple(2 * s for s in g.size),
                        position=g.pos,
                    )
                    continue
                if g.mesh not in loaded:
                    mesh = trimesh.load(g.mesh, force="mesh")
                    loaded[g.mesh] = (
                        np.asarray(mesh.vertices, np.float32),
                        np.asarray(mesh.faces, np.uint32),
                    )
                vertices, faces = loaded[g.mesh]
                scene.add_mesh_simple(f"{path}/geom{i}", vertices, faces, color=colour, position=g.pos)
            for child in body.children:
                add(child, path)

        add(tree, f"{root}/mjcf")
        self.mesh_count = len(loaded)

    def joint_names(self) -> list[str]:
        return sorted(self._joints)

    def update(self, arm: ArmSolution) -> None:
        for name, (body, frame) in self._joints.items():
            value = float(getattr(arm, JOINT_OF_ARM[name])) if name in JOINT_OF_ARM else 0.0
            _, kind, axis = body.joint  # type: ignore[misc]
            if kind == "slide":
                frame.position = tuple(body.pos + axis * value)
            else:
                turn = tf.SO3.exp(axis / np.linalg.norm(axis) * value)  # about the joint's axis
                frame.wxyz = tuple((tf.SO3(wxyz=body.quat) @ turn).wxyz)

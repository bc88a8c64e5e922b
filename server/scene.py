"""The 3D view of the lab (viser): the Fetch, the two desks, the participant's skeleton, OTP targets.

`LabScene` owns one `viser.ViserServer` (127.0.0.1, a free port by default;
viser silently takes the next port when the asked one is busy, so read
`.port`). The console embeds `http://<host>:<port>/` in an iframe; its WebSocket
opens only with the scene key and from the view's own Origin (`server/scene_access.py`),
so `.url` carries the key.

The `update_*` methods are cheap and thread-safe: they store the newest value
and a flusher thread applies it at most `max_rate_hz` times a second, so a
30 Hz pose stream and a 10 Hz state stream never queue up. Every node is
created once in `__init__` and only moved or recoloured afterwards, and the
base path is a fixed-size ring, so an hour-long session does not grow the
scene or viser's message buffer.
"""

from __future__ import annotations

import logging
import math
import threading
from collections import deque
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import viser
from viser._messages import RemoveNotificationMessage  # viser 1.1: what NotificationHandle.remove sends

from policy.keypoints import NUM_KEYPOINTS, SKELETON_BONES
from robot_bridge.lab import OTP_GOALS, LabLayout
from server.scene_access import SceneGate, scene_origins
from server.scene_fetch import build_fetch, quat_wxyz_from_xyzw, quat_yaw, solve_arm
from server.skeleton import along, confidence_colours, seat, skeleton_in_map

log = logging.getLogger(__name__)

OTP_NAMES = ("LEFT", "MIDDLE", "RIGHT")
SOFTWARE_WEBGL_NOTICE = "webgl-software-rendering"  # the id viser's client gives that notification
NOTICE_HIDE_DELAYS_S = (1.5, 4.0)
PATH_POINTS = 600  # ring buffer of base positions, one per 2 cm moved: the last few trips
PATH_MIN_STEP_M = 0.02


def _field(state: Any, name: str, default: Any = None) -> Any:
    """Read a field from a dict, a pydantic model or a dataclass alike."""
    if isinstance(state, Mapping):
        return state.get(name, default)
    return getattr(state, name, default)


def _text(value: Any) -> str | None:
    if value is None:
        return None
    return str(getattr(value, "value", value))


class LabScene:
    """The viser scene of one robot's lab; see the module docstring."""

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = 0,
        *,
        layout: LabLayout | None = None,
        urdf_path: Path | str | None = None,
        max_rate_hz: float = 30.0,
        rich_lighting: bool = False,
        allowed_origins: Iterable[str] = (),
        mjcf_fetch: bool = True,
    ):
        self.layout = layout or LabLayout()
        self.server = viser.ViserServer(host=host, port=port, label="handover-console lab", verbose=False)
        self.port = self.server.get_port()
        self.host = host
        self.gate = SceneGate(scene_origins(host, self.port, allowed_origins))
        self.gate.attach(self.server)
        # viser listens before the gate is in: drop whatever raced in (the scene is still empty).
        self.server._websock_server.disconnect_all_clients()
        self.robot_id: str | None = None  # the robot shown (see update_robot)
        self._last_robot_key: tuple | None = None
        self._lock = threading.Lock()
        self._pending: dict[str, Any] = {}
        self._period = 1.0 / max_rate_hz
        self._path: deque[np.ndarray] = deque(maxlen=PATH_POINTS)
        self._estimate: tuple[Mapping[Any, float] | None, Any | None] = (None, None)  # newest update_otp
        self._proposal_otp: tuple[str | None, float | None] = (None, None)  # update_proposal_otp

        self.server.on_client_connect(self._hide_software_webgl_notice)
        scene = self.server.scene
        scene.set_up_direction("+z")
        self.server.gui.configure_theme(show_logo=False, show_share_button=False, dark_mode=True)
        self.server.gui.main_panel.minimize()  # the console shows the controls; the view is the scene
        self._light(scene, rich_lighting)
        self._build_lab(scene)
        self._robot = scene.add_frame("/fetch", show_axes=False)
        self.fetch, self.fetch_kind = build_fetch(
            self.server, "/fetch", Path(urdf_path) if urdf_path else None, mjcf=mjcf_fetch
        )
        self._goal = scene.add_frame(
            "/fetch/handover_goal", axes_length=0.12, axes_radius=0.008, origin_radius=0.02
        )
        # The OTP targets are where the handover happens, in front of the participant (the goals of
        # OTP_GOALS from the robot's stop at the work desk), wherever the robot is now.
        self._otp = {
            name: scene.add_icosphere(
                f"/lab/otp/{name}",
                radius=1.0,
                color=(120, 120, 130),
                subdivisions=2,
                opacity=0.85,
                position=self.otp_position(name),
                scale=0.03,
            )
            for name in OTP_NAMES
        }
        # One label, over the predicted target (three would overlap in most views).
        self._otp_label = scene.add_label(
            "/lab/otp/label", "OTP", position=self.otp_position("MIDDLE", above=0.14), visible=False
        )
        self._status = scene.add_label("/fetch/status", "waiting for the robot", position=(0.0, 0.0, 1.75))
        self._path_lines = scene.add_line_segments(
            "/lab/base_path", np.zeros((PATH_POINTS - 1, 2, 3)), (70, 160, 255), thickness=0.015
        )
        self._bones = scene.add_line_segments(
            "/lab/participant/bones",
            np.zeros((len(SKELETON_BONES), 2, 3)),
            (200, 200, 200),
            thickness=0.02,
            visible=False,
        )
        self._keypoints = scene.add_point_cloud(
            "/lab/participant/keypoints",
            np.zeros((NUM_KEYPOINTS, 3)),
            (200, 200, 200),
            point_size=0.035,
            point_shape="circle",
            visible=False,
        )
        self._apply_robot({}, track=False)  # a placeholder pose until the robot reports
        self._place_camera()

        self._stop = threading.Event()
        self._flusher = threading.Thread(target=self._flush_loop, name="lab-scene-flush", daemon=True)
        self._flusher.start()

    # ------------------------------------------------------------- public API

    def update_robot(self, state: Any) -> None:
        """Newest robot state (RobotState, BackendState or a dict with the FACT robot fields).

        The view shows one robot: the first `robot_id` it sees (or the one given to `follow`);
        states of other robots are ignored.
        """
        robot_id = _field(state, "robot_id")
        if robot_id is not None and self.robot_id is None:
            self.robot_id = str(robot_id)
        if self._ours(robot_id):
            self._set_pending("robot", state)

    def update_participant(self, pose: Any, robot_id: str | None = None) -> None:
        """Newest pose: (25, 4) keypoints (x, y, z in [-1, 1], confidence) or 100 values; None hides it."""
        if self._ours(robot_id):
            self._set_pending("participant", pose)

    def update_otp(
        self, probabilities: Mapping[Any, float] | None, predicted: Any | None, robot_id: str | None = None
    ) -> None:
        """OTP estimate: targets sized by probability, the predicted one highlighted (and labelled unless a
        proposal's OTP is shown, see `update_proposal_otp`). Without probabilities and prediction (the OTP
        classifier did not run at this decision point) the last estimate stays, as in the console's panel."""
        if probabilities is None and predicted is None:
            return
        if self._ours(robot_id):
            self._set_pending("otp", (probabilities, predicted))

    def update_proposal_otp(
        self, otp: Any | None, probability: float | None = None, robot_id: str | None = None
    ) -> None:
        """The open proposal's OTP (None: no proposal with an OTP is open). While one is open the label and
        the highlighted target show it, as the console's OTP does (web/js/state.js `otpView`); the targets'
        sizes stay the live estimate. Repeating the same value sends nothing."""
        if not self._ours(robot_id):
            return
        value = (_text(otp), None if probability is None else float(probability))
        if value[0] is not None and value[0] not in OTP_NAMES:
            raise ValueError(f"unknown proposal OTP {value[0]!r}")
        with self._lock:
            if value == self._proposal_otp:
                return
            self._proposal_otp = value
            self._pending.setdefault("otp", self._estimate)

    @staticmethod
    def _hide_software_webgl_notice(client: viser.ClientHandle) -> None:
        """viser's client shows "Software WebGL rendering detected" over the top left of the view on every
        load in a machine without a GPU (the lab's laptops, headless Chromium) and keeps it until closed:
        hide it by its id (`notifications.hide`) when the client connects and twice more, as the client
        may show it just after connecting. The console says nothing is wrong; the frame rate is in
        docs/BENCHMARKS.md."""

        def hide() -> None:
            try:
                client._websock_connection.queue_message(RemoveNotificationMessage(SOFTWARE_WEBGL_NOTICE))
            except Exception as exc:  # a client gone meanwhile: nothing to hide
                log.debug("3D view: could not hide the WebGL notice: %s", exc)

        hide()
        for delay in NOTICE_HIDE_DELAYS_S:
            timer = threading.Timer(delay, hide)
            timer.daemon = True
            timer.start()

    def otp_position(self, name: str, above: float = 0.0) -> tuple[float, float, float]:
        """An OTP target in the lab frame: its OTP_GOALS goal taken from the robot's stop at the work desk."""
        (gx, gy, gz), _ = OTP_GOALS[name]  # type: ignore[index]
        x, y = along(self.layout.work_stop, gx, gy)
        return (float(x), float(y), gz + above)

    def follow(self, robot_id: str) -> None:
        """Show this robot from now on (its next state moves the Fetch there)."""
        self.robot_id = robot_id
        self._path.clear()  # deque.clear is atomic; the flusher only appends

    def _ours(self, robot_id: Any) -> bool:
        # Updates without a robot id are taken as the followed robot's (one robot per server).
        return robot_id is None or self.robot_id is None or str(robot_id) == self.robot_id

    def flush(self) -> None:
        """Apply whatever is pending now (the flusher thread does this on its own)."""
        with self._lock:
            pending, self._pending = self._pending, {}
        for kind, value in pending.items():
            try:
                {"robot": self._apply_robot, "participant": self._apply_participant, "otp": self._apply_otp}[
                    kind
                ](value)
            except (TypeError, ValueError, KeyError, IndexError) as exc:
                # Bad data from one message must not stop the view for the rest of the session.
                log.warning("3D view: ignored a bad %s update: %s", kind, exc)

    @property
    def url(self) -> str:
        """The view's page with the scene key; the same URL with ws:// is its WebSocket."""
        return self.url_for(self.host)

    def url_for(self, host: str) -> str:
        return f"http://{host}:{self.port}/?key={self.gate.key}"

    @property
    def browser_url(self) -> str:
        """The view on its own in a browser: viser's client takes its WebSocket URL (with the key) from
        `?websocket=` (web/js/scene_link.js does the same for the console's iframe)."""
        return f"http://{self.host}:{self.port}/?websocket=ws://{self.host}:{self.port}/?key={self.gate.key}"

    def node_count(self) -> int:
        """Scene nodes currently alive (for checking that updates do not add nodes)."""
        return len(self.server.scene._handle_from_node_name)

    def close(self) -> None:
        self._stop.set()
        self._flusher.join(timeout=2.0)
        self.server.stop()

    def __enter__(self) -> LabScene:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------- internals

    def _set_pending(self, kind: str, value: Any) -> None:
        with self._lock:
            self._pending[kind] = value

    def _flush_loop(self) -> None:
        while not self._stop.wait(self._period):
            self.flush()

    @staticmethod
    def _light(scene: viser.SceneApi, rich: bool) -> None:
        if rich:  # viser's HDRI environment and shadows: good on a GPU
            scene.configure_default_lights(enabled=True, cast_shadow=True)
            return
        # Plain lights, no environment map, no shadows: a software (SwiftShader) renderer shows
        # the first lit frame ~5x sooner and redraws several times cheaper.
        scene.configure_environment_map(None)
        scene.configure_default_lights(enabled=False)
        scene.add_light_ambient("/lights/ambient", intensity=1.2)
        scene.add_light_hemisphere("/lights/sky", intensity=1.5)
        scene.add_light_directional(
            "/lights/sun", intensity=2.0, position=(1.0, -2.0, 4.0), cast_shadow=False
        )

    def _build_lab(self, scene: viser.SceneApi) -> None:
        lay = self.layout
        scene.add_grid(
            "/lab/floor",
            width=8.0,
            height=6.0,
            cell_size=0.5,
            position=(-1.0, lay.work_stop[1], 0.0),
            plane_color=(92, 98, 110),
            plane_opacity=1.0,
            cell_color=(120, 126, 138),
            section_color=(150, 158, 170),
        )
        for name, stop, colour in (
            ("work_desk", lay.work_stop, (176, 132, 90)),
            ("storage_desk", lay.storage_stop, (120, 130, 150)),
        ):
            self._add_desk(scene, f"/lab/{name}", along(stop, lay.desk_distance), stop[2], colour)
        self._seat = seat(lay)
        chair = self._seat[0]
        scene.add_box(
            "/lab/chair",
            color=(70, 75, 90),
            dimensions=(0.45, 0.45, 0.45),
            position=(*chair, 0.225),
            wxyz=quat_yaw(lay.work_stop[2]),
        )
        # The experimenter stands behind the storage desk: a plain figure, not tracked.
        person = along(lay.storage_stop, lay.desk_distance + 0.7)
        scene.add_cylinder(
            "/lab/experimenter/body",
            radius=0.15,
            height=1.45,
            color=(90, 110, 150),
            position=(*person, 0.725),
        )
        scene.add_icosphere(
            "/lab/experimenter/head", radius=0.12, color=(230, 200, 170), position=(*person, 1.6)
        )
        scene.add_label("/lab/experimenter/label", "experimenter", position=(*person, 1.9))
        scene.add_label("/lab/participant/label", "participant", position=(*chair, 1.75))

    def _add_desk(
        self,
        scene: viser.SceneApi,
        name: str,
        centre: np.ndarray,
        heading: float,
        colour: tuple[int, int, int],
    ) -> None:
        depth, width, height = self.layout.desk_size
        q = quat_yaw(heading)
        scene.add_box(
            f"{name}/top",
            color=colour,
            dimensions=(depth, width, 0.04),
            position=(*centre, height - 0.02),
            wxyz=q,
        )
        c, s = math.cos(heading), math.sin(heading)
        for i, (dx, dy) in enumerate(((1, 1), (1, -1), (-1, 1), (-1, -1))):
            lx, ly = dx * (depth / 2 - 0.05), dy * (width / 2 - 0.05)
            pos = (centre[0] + c * lx - s * ly, centre[1] + s * lx + c * ly, (height - 0.04) / 2)
            scene.add_box(
                f"{name}/leg{i}", color=(60, 60, 66), dimensions=(0.04, 0.04, height - 0.04), position=pos
            )

    def _place_camera(self) -> None:
        lay = self.layout
        middle = (np.array(lay.work_stop[:2]) + np.array(lay.storage_stop[:2])) / 2
        self.server.initial_camera.look_at = (middle[0] - 0.55, middle[1], 0.75)
        self.server.initial_camera.position = (middle[0] - 0.75, middle[1] - 3.1, 2.0)

    def _apply_robot(self, state: Any, track: bool = True) -> None:
        x = float(_field(state, "base_x", self.layout.storage_stop[0]))
        y = float(_field(state, "base_y", self.layout.storage_stop[1]))
        theta = float(_field(state, "base_theta", self.layout.storage_stop[2]))
        if not all(map(math.isfinite, (x, y, theta))):
            raise ValueError(f"base pose ({x}, {y}, {theta}) is not finite")
        self._robot.position = (x, y, 0.0)
        self._robot.wxyz = tuple(quat_yaw(theta))
        gripper = tuple(_field(state, "gripper", None) or (0.30, 0.0, 0.90, 0.0, 0.0, 0.0, 1.0))
        goal = tuple(
            _field(state, "handover_goal", None) or (*OTP_GOALS["MIDDLE"][0], *OTP_GOALS["MIDDLE"][1])
        )  # type: ignore[index]
        if len(gripper) != 7 or len(goal) != 7:
            raise ValueError("gripper and handover_goal need 7 values (x, y, z, qx, qy, qz, qw)")
        lift = _field(state, "torso_lift", None)
        status = self._status_text(state)
        # A robot waiting at a desk sends the same pose for minutes: skip re-solving the arm.
        key = (x, y, theta, gripper, goal, lift, status)
        if key == self._last_robot_key:
            return
        self._last_robot_key = key
        arm = solve_arm(gripper, np.array(goal[:3]), torso_lift=lift if lift is not None else 0.10)  # type: ignore[arg-type]
        self.fetch.update(arm)
        self._goal.position = tuple(goal[:3])
        self._goal.wxyz = tuple(quat_wxyz_from_xyzw(goal[3:]))
        self._status.text = status
        if track:
            self._extend_path(np.array([x, y, 0.02]))

    @staticmethod
    def _status_text(state: Any) -> str:
        if _field(state, "estopped", False):
            return "E-STOPPED"
        primitive = _text(_field(state, "primitive"))
        phase = _text(_field(state, "status")) or "idle"
        if primitive is None:
            return phase
        held = " (held)" if _field(state, "held", False) else ""
        return f"{primitive} {round(100 * float(_field(state, 'progress', 0.0)))}%{held}"

    def _extend_path(self, point: np.ndarray) -> None:
        if self._path and np.linalg.norm(self._path[-1] - point) < PATH_MIN_STEP_M:
            return
        self._path.append(point)
        pts = np.array(self._path)
        # Fixed segment count: the unused tail collapses onto the newest point.
        full = np.repeat(pts[-1:], PATH_POINTS, axis=0)
        full[: len(pts)] = pts
        self._path_lines.points = np.stack([full[:-1], full[1:]], axis=1)

    def _apply_participant(self, pose: Any) -> None:
        placed = None if pose is None else skeleton_in_map(pose, *self._seat)
        if placed is None:  # before the first pose message every confidence is 0
            self._bones.visible = self._keypoints.visible = False
            return
        world, confidence = placed
        bones = np.array(SKELETON_BONES)
        bone_conf = np.minimum(confidence[bones[:, 0]], confidence[bones[:, 1]])
        self._bones.points = world[bones]
        self._bones.colors = np.repeat(confidence_colours(bone_conf)[:, None, :], 2, axis=1)
        self._keypoints.points = world.astype(np.float32)
        self._keypoints.colors = confidence_colours(confidence)
        self._bones.visible = self._keypoints.visible = True

    def _apply_otp(self, value: tuple[Mapping[Any, float] | None, Any | None]) -> None:
        probabilities, predicted = value
        probs = {_text(k): float(v) for k, v in (probabilities or {}).items()}
        unknown = set(probs) - set(OTP_NAMES)
        if unknown:
            raise ValueError(f"unknown OTP names {sorted(unknown)}")
        chosen = _text(predicted)
        if chosen is not None and chosen not in OTP_NAMES:
            raise ValueError(f"unknown predicted OTP {chosen!r}")
        self._estimate = value
        p = probs.get(chosen)
        proposed, proposed_p = self._proposal_otp
        if proposed is not None:  # the console's one OTP: the open proposal's, with its frame's probability
            chosen, p = proposed, proposed_p
        for name in OTP_NAMES:
            size = probs.get(name)
            handle = self._otp[name]
            handle.scale = 0.03 + 0.07 * (size if size is not None else 0.0)
            handle.color = (255, 200, 40) if name == chosen else (120, 120, 130)
        if chosen is None:
            self._otp_label.visible = False
            return
        # Rounded half up, as the console's pct() (Math.round), so the label and the panel read alike.
        self._otp_label.text = f"OTP {chosen}" + ("" if p is None else f" {math.floor(100 * p + 0.5)}%")
        self._otp_label.position = self.otp_position(chosen, above=0.14)
        self._otp_label.visible = True

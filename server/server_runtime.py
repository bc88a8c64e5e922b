"""`ServerRuntime`: everything one server process runs - built per app, started and stopped by its lifespan.

One Zenoh session; robots discovered by their liveliness tokens; a LiveSession
and a `RobotClient` (heartbeats, controller token) per robot; the study-record
writer; the WebSocket hub; the optional viser scene; a 20 Hz ticker that also heartbeats
every robot (from the event loop, so a hung loop lets the robots hold).
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
import uuid
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

from migrations import SCHEMA_VERSION
from robot_bridge.protocol import PROTOCOL_VERSION, all_robots_alive_key, robot_id_from_key
from server import live_record as rec
from server.api_models import Mode
from server.auth import TokenBook, prepare_tokens
from server.cameras import CameraCache
from server.control import ActionError
from server.hub import Hub
from server.live import CommandLink, LiveSession
from server.people import PersonBook
from server.policy_port import PolicyFactory
from server.recorder import Recorder, read_store
from server.retrain_jobs import RetrainJobs
from server.settings import Settings, SettingsError
from server.store import Store, open_store

log = logging.getLogger(__name__)
T = TypeVar("T")
TICK_S = 0.05
# Each info query waits INFO_TIMEOUT_S; a robot that has not answered is refused (never commanded) and
# asked again after these pauses (then every 5 s) while its liveliness token is up.
INFO_TIMEOUT_S = 2.0
INFO_RETRY_S = (0.5, 1.0, 2.0, 5.0)
MALFORMED_EVENT_INTERVAL_S = 5.0  # at most one `malformed` events row per (robot, reason) per interval


class ServerRuntime:
    def __init__(self, settings: Settings, rotate_tokens: bool = False):
        self.settings = settings
        self.rotate_tokens = rotate_tokens
        self.server_id = settings.server_id or f"server-{uuid.uuid4().hex[:8]}"
        self.hub = Hub()
        record = Path(f"{settings.database}.cameras") if settings.record_cameras else None
        self.cameras = CameraCache(record_dir=record)  # the newest frame per robot camera (server/cameras.py)
        self.recorder = Recorder(settings.database, settings.telemetry_flush_s)
        self.retrain_jobs = RetrainJobs(
            settings.database, settings.resolved_models_dir(), self.recorder, settings.retrain_threads
        )
        self.lives: dict[str, LiveSession] = {}
        self.clients: dict[str, object] = {}
        self.tokens = TokenBook()
        self.people = PersonBook()  # client id -> the name given at login (server/people.py)
        self.policies: PolicyFactory | None = None
        self.scene = None
        self.zenoh_session = None
        self.loop: asyncio.AbstractEventLoop | None = None
        self.port = settings.port
        self._reader: Store | None = None
        self._read_lock = threading.Lock()
        self._ticker: asyncio.Task | None = None
        self._entities: list = []
        self._creating: dict[str, asyncio.Task] = {}
        self.refused: dict[str, str] = {}  # robot id -> why it is not attached (health shows it)
        self._announced: set[str] = set()  # robots whose liveliness token is up
        self._malformed_noted: dict[tuple[str, str], int] = {}  # (robot, reason) -> count already recorded
        self._malformed_noted_at = 0.0

    # ------------------------------------------------------------ lifecycle

    async def start(self) -> None:
        self.loop = asyncio.get_running_loop()
        setup = open_store(self.settings.database)  # applies migrations
        try:
            self.tokens = prepare_tokens(setup, self.settings, rotate=self.rotate_tokens)
            # Sessions a crashed run left open end at their last recorded step.
            setup.db.execute(
                "UPDATE sessions SET ended_at = coalesce((SELECT sessions.started_at + max(f.time_s) FROM frames f"
                " WHERE f.session_id = sessions.id), started_at) WHERE source = 'live' AND ended_at IS NULL"
            )
            setup.conn.commit()
        finally:
            setup.close()
        self._reader = read_store(self.settings.database)
        try:
            self.policies = PolicyFactory(
                self.settings.policy,
                self.settings.model_path,
                self.settings.thresholds,
                self.settings.vote_window_s,
            )
        except ValueError as exc:  # BundleError
            raise SettingsError(f"cannot load the policy: {exc}") from None
        self.recorder.start()
        self._register_model()
        if self.settings.scene_enabled:
            self._start_scene()
        if self.settings.zenoh_enabled:
            self._open_zenoh()
        self._ticker = self.loop.create_task(self._tick_forever())

    async def stop(self) -> None:
        if self._ticker:
            self._ticker.cancel()
        for task in list(self._creating.values()):  # e.g. still asking a refused robot for its info
            task.cancel()
        for entity in self._entities:
            _quietly(entity.undeclare)
        for client in self.clients.values():
            _quietly(client.close)
        for live in self.lives.values():
            session_id, time_s = live.session_id, live.session_time()
            live.unbind_session()
            if session_id is not None:  # a clean shutdown ends the open sessions now
                self.recorder.durable_future(
                    lambda s, sid=session_id, t=time_s: rec.end_live_session(s, sid, t)
                )
        if self.zenoh_session is not None:
            _quietly(self.zenoh_session.close)
        self.cameras.close()
        if self.scene is not None:
            _quietly(self.scene.close)
        self.recorder.close()
        if self._reader is not None:
            self._reader.close()

    def _open_zenoh(self) -> None:
        from robot_bridge.link import LinkConfig, LinkConfigError, open_session, to_loop

        try:
            link = LinkConfig(
                connect=tuple(self.settings.zenoh_connect),
                listen=tuple(self.settings.zenoh_listen),
                config_file=self.settings.zenoh_config_file,
            )
            self.zenoh_session = open_session(link)
        except LinkConfigError as exc:
            raise SettingsError(str(exc)) from None
        import zenoh

        def on_liveliness(sample) -> None:
            try:
                robot_id = robot_id_from_key(str(sample.key_expr))
            except ValueError:
                return
            self._robot_liveliness(robot_id, sample.kind == zenoh.SampleKind.PUT)

        self._entities.append(
            self.zenoh_session.liveliness().declare_subscriber(
                all_robots_alive_key(), to_loop(self.loop, on_liveliness), history=True
            )
        )

    def _start_scene(self) -> None:
        try:
            from server.scene import LabScene
        except ImportError:
            log.warning("3D scene not available (server/scene.py missing)")
            return
        try:
            self.scene = LabScene(
                host=self.settings.host,
                port=self.settings.scene_port,
                urdf_path=self.settings.scene_urdf_path,
                allowed_origins=self.settings.allowed_origins,
            )
        except Exception:
            log.exception("3D scene failed to start; continuing without it")

    def _register_model(self) -> None:
        from server.training_data import register_model

        assert self.policies is not None
        bundle = self.policies.bundle
        if bundle is not None:
            registered = self.recorder.durable_future(lambda store: register_model(store, bundle))
            registered.add_done_callback(_log_failure("registering the start-up model"))
            return
        # The scripted policy has no bundle, but its predictions still name a version.
        self.recorder.telemetry(
            "INSERT OR IGNORE INTO models (version, path, fingerprint, manifest, created_at) VALUES (?, '', '', '{}', ?)",
            (self.policies.model_version, time.time()),
        )

    # ------------------------------------------------------------ robots

    def _robot_liveliness(self, robot_id: str, alive: bool) -> None:
        (self._announced.add if alive else self._announced.discard)(robot_id)
        if not alive:
            self.refused.pop(robot_id, None)
        live = self.lives.get(robot_id)
        if live is not None:
            live.on_alive(alive)
        elif alive and robot_id not in self._creating:
            self._creating[robot_id] = self.loop.create_task(self._discover(robot_id))

    async def _discover(self, robot_id: str) -> None:
        from robot_bridge.client import RobotClient
        from robot_bridge.link import to_loop

        client = None
        try:
            client = RobotClient(self.zenoh_session, robot_id, self.server_id)
            client.watch_bridges()
            attempt = 0  # docs/PROTOCOL.md, "A server's sequence": info before anything else
            while (problem := await asyncio.to_thread(client.verify, INFO_TIMEOUT_S)) and client.info is None:
                if robot_id not in self._announced:  # gone while we asked
                    self.refused.pop(robot_id, None)
                    _quietly(client.close)
                    return
                if robot_id not in self.refused:
                    log.warning("robot %s refused: %s", robot_id, problem)
                self.refused[robot_id] = problem
                await asyncio.sleep(INFO_RETRY_S[min(attempt, len(INFO_RETRY_S) - 1)])
                attempt += 1
            if robot_id in self.refused:
                log.info("robot %s answered its info query: no longer refused", robot_id)
            self.refused.pop(robot_id, None)
            self.clients[robot_id] = client
            live = await self.add_robot(robot_id, CheckedLink(robot_id, client))
            client.on_state(to_loop(self.loop, live.on_state))
            client.on_pose(to_loop(self.loop, live.on_pose))
            client.on_event(to_loop(self.loop, live.on_event))
            client.on_ack(to_loop(self.loop, live.on_ack))
            client.on_robot_liveliness(to_loop(self.loop, live.on_alive))
            client.attach(None)  # heartbeats come from the ticker: if the event loop hangs, the robot holds
            self._entities.append(self.cameras.subscribe(self.zenoh_session, robot_id))
            live.on_alive(True)
            log.info("robot %s found", robot_id)
        except Exception:
            log.exception("could not attach robot %s", robot_id)
            if client is not None and robot_id not in self.clients:
                _quietly(client.close)
        finally:
            self._creating.pop(robot_id, None)

    async def add_robot(self, robot_id: str, link: CommandLink) -> LiveSession:
        """A LiveSession for `robot_id`, recording into its open session (one is opened if none is)."""
        assert self.policies is not None
        shown = any(lv.scene is not None for lv in self.lives.values())  # one 3D lab: the first robot's
        live = LiveSession(
            robot_id,
            settings=self.settings,
            recorder=self.recorder,
            hub=self.hub,
            policy=self.policies.for_robot(robot_id),
            link=link,
            scene=None if shown else self.scene,
            model_version=self.policies.model_version,
            people=self.people,
        )
        self.lives[robot_id] = live
        found = self.read(
            lambda s: s.db.execute(
                "SELECT id, started_at, condition FROM sessions WHERE robot_id = ? AND source = 'live' AND ended_at IS NULL"
                " ORDER BY id DESC LIMIT 1",
                [robot_id],
            ).fetchone()
        )
        if found is None:
            mode = live.mode.value
            found = await self.recorder.durable(
                lambda s: (
                    *rec.start_live_session(
                        s,
                        robot_id,
                        mode,
                        None,
                        self.policies.model_version,
                        "opened automatically: no session was open",
                    ),
                    mode,
                )
            )
        live.bind_session(found[0], found[1], found[2] if found[2] in {m.value for m in Mode} else None)
        return live

    async def open_session(
        self, participant_code: str, condition: str, robot_id: str, notes: str = ""
    ) -> int:
        """End the robot's open session, start a new one and record the robot's live data into it."""
        from server import study

        version = self._model_version_of(robot_id)
        session_id, started = await self.recorder.durable(
            lambda s: study.open_session(s, participant_code, condition, robot_id, version, notes)
        )
        live = self.lives.get(robot_id)
        if live is not None:
            live.unbind_session()
            live.bind_session(session_id, started, condition)
        return session_id

    async def end_session(self, session_id: int) -> None:
        """End a session; its robot goes on recording into a new automatic one (decisions are never unrecorded)."""
        live = next((lv for lv in self.lives.values() if lv.session_id == session_id), None)
        time_s = live.session_time() if live else 0.0
        await self.recorder.durable(lambda s: rec.end_live_session(s, session_id, time_s))
        if live is not None:
            live.unbind_session()
            mode, version = live.mode.value, live.model_version
            new_id, started = await self.recorder.durable(
                lambda s: rec.start_live_session(
                    s, live.robot_id, mode, None, version, "opened automatically after a session ended"
                )
            )
            live.bind_session(new_id, started)

    def _model_version_of(self, robot_id: str) -> str | None:
        live = self.lives.get(robot_id)
        if live is not None and live.model_version:
            return live.model_version
        return self.policies.model_version if self.policies else None

    def deployed_model_version(self) -> str | None:
        """The bundle version the first robot runs (else the default bundle's); None with the scripted policy."""
        for _, live in sorted(self.lives.items()):
            bundle = live.policy.bundle
            if bundle is not None:
                return bundle.version
        bundle = self.policies.bundle if self.policies else None
        return bundle.version if bundle is not None else None

    def live(self, robot_id: str) -> LiveSession:
        live = self.lives.get(robot_id)
        if live is None:
            raise ActionError(
                404, f"no robot {robot_id!r} (known: {', '.join(sorted(self.lives)) or 'none'})"
            )
        return live

    async def _tick_forever(self) -> None:
        last_beat = 0.0
        while True:
            await asyncio.sleep(min(TICK_S, self.settings.heartbeat_period_s))
            now = time.time()
            if now - last_beat >= self.settings.heartbeat_period_s * 0.9:
                last_beat = now
                for client in list(self.clients.values()):
                    try:
                        client.beat()
                    except Exception:
                        log.exception("heartbeat failed")
                if now - self._malformed_noted_at >= MALFORMED_EVENT_INTERVAL_S:
                    self._malformed_noted_at = now
                    self._note_malformed()
            for live in list(self.lives.values()):
                try:
                    live.tick(now)
                except Exception:
                    log.exception("tick of robot %s failed", live.robot_id)

    def _note_malformed(self) -> None:
        """One `malformed` event per (robot, reason) that dropped payloads since the last note (every 5 s)."""
        for robot_id, client in self.clients.items():
            live = self.lives.get(robot_id)
            for reason, count in list(getattr(client, "malformed_by_reason", {}).items()):
                before = self._malformed_noted.get((robot_id, reason), 0)
                if count <= before or live is None:
                    continue
                self._malformed_noted[(robot_id, reason)] = count
                live.record_event(
                    "malformed",
                    {
                        "reason": reason,
                        "count": count - before,
                        "total": count,
                        "latest": client.last_malformed.get(reason, ""),
                    },
                )

    # ------------------------------------------------------------ reads

    def read(self, fn: Callable[[Store], T]) -> T:
        """Run a read on the shared read connection (serialised; SQLite reads are fast)."""
        assert self._reader is not None, "runtime not started"
        with self._read_lock:
            return fn(self._reader)

    def session_time(self, session_id: int) -> float:
        live = next((lv for lv in self.lives.values() if lv.session_id == session_id), None)
        if live is not None:
            return live.session_time()
        started = self.read(
            lambda s: s.db.execute("SELECT started_at FROM sessions WHERE id = ?", [session_id]).fetchone()
        )
        return max(0.0, time.time() - started[0]) if started else 0.0

    def config_view(self, host: str | None = None):
        """`host`: how the browser reached us, so the 3D view's URL works from its side (not 0.0.0.0)."""
        from server.api_models import ConfigView

        first = next(iter(self.lives.values()), None)
        thresholds = {k: list(v) for k, v in first.policy.thresholds.items()} if first else {}
        if not thresholds and self.policies and self.policies.bundle is not None:
            thresholds = {
                c: list(self.policies.bundle.thresholds(c)) for c in self.policies.bundle.classifiers
            }
        scene_url = None
        if self.scene is not None:
            scene_url = self.scene.url_for(host or self.settings.host)  # carries the scene key
        return ConfigView(
            grace_period_s=self.settings.grace_period_s,
            proposal_expiry_s=self.settings.proposal_expiry_s,
            max_prediction_age_s=self.settings.max_prediction_age_s,
            thresholds=thresholds,
            vote_window_s=first.policy.vote_window_s if first else (self.settings.vote_window_s or 0.5),
            scene_url=scene_url,
            model_version=self.policies.model_version if self.policies else None,
        )

    def health(self) -> dict:
        now = time.time()
        robots = [
            {
                "robot_id": r,
                "alive": live.alive,
                "last_state_age_s": None
                if live.state_received_at is None
                else round(now - live.state_received_at, 3),
                **_link_health(self.clients.get(r)),
            }
            for r, live in sorted(self.lives.items())
        ]
        from server import __version__

        return {
            "server_version": __version__,
            "schema_version": SCHEMA_VERSION,
            "protocol_version": PROTOCOL_VERSION,
            "robots": robots,
            "refused_robots": [{"robot_id": r, "reason": why} for r, why in sorted(self.refused.items())],
            "recording": self.recorder.status(),
        }


class CheckedLink:
    """A robot's `RobotClient` as a LiveSession's CommandLink: a link in doubt refuses commands with a 409
    (before anything is recorded), except ESTOP and HOLD (see RobotClient.problem)."""

    def __init__(self, robot_id: str, client):
        self.robot_id, self.client = robot_id, client

    def make_command(self, action, otp=None):
        from robot_bridge.client import ALWAYS_ALLOWED

        problem = self.client.problem()
        if problem is not None and action not in ALWAYS_ALLOWED:
            raise ActionError(409, f"robot {self.robot_id} is not commanded: {problem}")
        return self.client.make_command(action, otp)

    def publish(self, command) -> None:
        from robot_bridge.client import LinkRefused

        try:
            self.client.publish(command)
        except LinkRefused as exc:
            raise ActionError(409, f"robot {self.robot_id}: {exc}") from None


def _link_health(client) -> dict:
    if client is None:
        return {}
    return {
        "link_problem": client.problem(),
        "malformed": client.malformed,
        "malformed_by_reason": dict(client.malformed_by_reason),
    }


def _quietly(fn: Callable[[], object]) -> None:
    try:
        fn()
    except Exception:
        log.debug("cleanup step failed", exc_info=True)


def _log_failure(what: str) -> Callable[[object], None]:
    """A Future callback that logs the future's exception, so a failed background write is never silent."""

    def check(future) -> None:
        if future.exception() is not None:
            log.error("%s failed: %s", what, future.exception())

    return check

"""Starting the ROS 1 side from the venv: `roscore` on a port with a scratch ROS_HOME, and the fake Fetch.

For `handover-console demo --backend ros` (server/serve.py) and the ROS tests (tests/integration/ros_rig.py).
Both run as real processes in their own process groups (stopped as groups: roscore's rosmaster and rosout
go with it), their output in log files under the ROS home; starting waits on a deadline, and a missing
ROS install or a process that does not come up is a `RosLaunchError` with one line saying why.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import tempfile
import time
import xmlrpc.client
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from robot_bridge.ros.channel import PACKAGE_ROOT
from robot_bridge.ros.config import RosConfigError, load_ros_config

INSTALL_HINT = "run scripts/install-ros.sh (as root)"
STARTUP_TIMEOUT_S = 30.0  # roscore or a rospy node on a busy 2-core machine
Wrap = Callable[[list[str]], list[str]]  # e.g. a die-with-parent wrapper (server/serve.py)


class RosLaunchError(RuntimeError):
    """ROS is not installed, or roscore / the fake Fetch did not start; the message is one line."""


def check_ros_installed(ros_python: str = "/usr/bin/python3") -> None:
    """roscore on PATH and `ros_python` importing rospy and tf2_ros; else a RosLaunchError naming what is not."""
    if shutil.which("roscore") is None:
        raise RosLaunchError(f"ROS 1 is not installed (no roscore on PATH): {INSTALL_HINT}")
    try:
        done = subprocess.run(
            [ros_python, "-c", "import rospy, tf2_ros"], capture_output=True, text=True, timeout=60
        )
    except (OSError, subprocess.TimeoutExpired) as exc:
        raise RosLaunchError(f"cannot run ros_python {ros_python} ({exc}): {INSTALL_HINT}") from None
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["no output"])[-1]
        raise RosLaunchError(f"ros_python {ros_python} cannot import rospy ({last}): {INSTALL_HINT}")


def ros_env(master_uri: str, home: Path, base: dict | None = None) -> dict[str, str]:
    """`base` (default os.environ) pointed at `master_uri`, logs in `home`, every node on loopback."""
    env = {**(os.environ if base is None else base), "ROS_MASTER_URI": master_uri}
    env.update(
        ROS_HOME=str(home), ROS_LOG_DIR=str(home), ROS_HOSTNAME="127.0.0.1"
    )  # 127.x: nodes bind loopback
    env.pop("ROS_IP", None)
    return env


def stop_group(proc: subprocess.Popen, first: int = signal.SIGINT, timeout: float = 10.0) -> None:
    """`first` to the process group of `proc` (its own session), then SIGKILL to the group after `timeout`."""
    if proc.poll() is None:
        try:
            os.killpg(proc.pid, first)
            proc.wait(timeout)
        except ProcessLookupError:
            pass
        except subprocess.TimeoutExpired:
            pass
    try:  # whatever is left in the group (roscore's children after a kill, a node that ignored `first`)
        os.killpg(proc.pid, signal.SIGKILL)
    except (ProcessLookupError, PermissionError):
        pass
    proc.wait()


def _tail(path: Path) -> str:
    try:
        lines = path.read_text(errors="replace").strip().splitlines()
    except OSError:
        return "no output"
    return lines[-1] if lines else "no output"


class _RosProcess:
    """A ROS-side process in its own session, its output in `log`, started until `_ready()` or a deadline."""

    what = "the process"
    log: Path

    def _launch(self, cmd: list[str], env: dict[str, str], timeout: float, cwd: Path | None = None) -> None:
        with open(self.log, "wb") as out:
            self.proc = subprocess.Popen(
                cmd,
                cwd=cwd,
                env=env,
                stdout=out,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,
            )
        self.pid = self.proc.pid
        deadline = time.monotonic() + timeout
        while not self._ready():
            if self.proc.poll() is not None or time.monotonic() > deadline:
                why = "exited" if self.proc.poll() is not None else f"not ready after {timeout:.0f} s"
                self.stop()
                raise RosLaunchError(f"{self.what} {why}: {_tail(self.log)}")
            time.sleep(0.05)

    def _ready(self) -> bool:
        raise NotImplementedError

    def stop(self) -> None:
        stop_group(self.proc)  # SIGINT: roslaunch stops rosmaster and rosout; the fake Fetch's loop ends


class RosCore(_RosProcess):
    """`roscore -p PORT` with ROS_HOME = `home`; `env` points other processes at it."""

    def __init__(self, home: Path, port: int, wrap: Wrap = list, timeout: float = STARTUP_TIMEOUT_S):
        roscore = shutil.which("roscore")
        if roscore is None:
            raise RosLaunchError(f"ROS 1 is not installed (no roscore on PATH): {INSTALL_HINT}")
        home.mkdir(parents=True, exist_ok=True)
        self.port, self.uri, self.what = port, f"http://127.0.0.1:{port}", f"roscore on port {port}"
        self.env = ros_env(self.uri, home)
        self.log = home / "roscore.log"
        self._launch(wrap([roscore, "-p", str(port)]), self.env, timeout)

    def _ready(self) -> bool:
        try:
            code, _, _ = xmlrpc.client.ServerProxy(self.uri).getPid("/handover_console")
            return code == 1
        except OSError:
            return False


class FakeFetchNode(_RosProcess):
    """`ros_python -m robot_bridge.ros.fake_fetch [--config FILE] ARGS` on the master of `env`, until ready."""

    what = "the fake Fetch"

    def __init__(
        self,
        env: dict[str, str],
        log: Path,
        config: Path | None = None,
        args: Sequence[str] = (),
        ros_python: str = "/usr/bin/python3",
        wrap: Wrap = list,
        timeout: float = STARTUP_TIMEOUT_S,
    ):
        self.log = log
        env = {**env, "PYTHONPATH": str(PACKAGE_ROOT), "PYTHONUNBUFFERED": "1"}
        config_args = ["--config", str(config)] if config else []
        cmd = [ros_python, "-m", "robot_bridge.ros.fake_fetch", *config_args, *args]
        self._launch(wrap(cmd), env, timeout, cwd=PACKAGE_ROOT)

    def _ready(self) -> bool:
        try:
            return '{"k": "ready"}' in self.log.read_text(errors="replace")
        except OSError:
            return False


@dataclass(frozen=True)
class FakeFetchWorld:
    """A running roscore + fake Fetch: `env` for the processes that join them (the bridge)."""

    core: RosCore
    fetch: FakeFetchNode
    home: Path

    @property
    def env(self) -> dict[str, str]:
        return self.core.env


@contextmanager
def fake_fetch_world(config: Path | None = None, wrap: Wrap = list) -> Iterator[FakeFetchWorld]:
    """roscore on a free loopback port with a scratch ROS_HOME, the fake Fetch on it (`config`: the ROS
    backend's file, also for the fake Fetch), stopped and removed on exit. RosLaunchError when ROS is not
    installed or does not start, in one line."""
    try:
        ros_python = load_ros_config(config).ros_python
    except RosConfigError as exc:
        raise RosLaunchError(str(exc)) from None
    check_ros_installed(ros_python)
    home = Path(tempfile.mkdtemp(prefix="handover-ros-"))
    try:
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        core = RosCore(home, port, wrap)
        try:
            fetch = FakeFetchNode(core.env, home / "fake_fetch.log", config, ros_python=ros_python, wrap=wrap)
            try:
                yield FakeFetchWorld(core, fetch, home)
            finally:
                fetch.stop()
        finally:
            core.stop()
    finally:
        shutil.rmtree(home, ignore_errors=True)


__all__ = [
    "FakeFetchWorld",
    "fake_fetch_world",
    "RosCore",
    "FakeFetchNode",
    "RosLaunchError",
    "check_ros_installed",
    "ros_env",
    "stop_group",
]

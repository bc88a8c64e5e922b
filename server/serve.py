"""Running the server: `serve` (uvicorn on a socket we bind, login URLs printed) and `demo` (+ a sim bridge).

Both are library functions the CLI wraps and tests call. We bind the socket
ourselves so `--port 0` works and the printed URLs carry the real port.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import webbrowser
from collections.abc import Callable
from pathlib import Path

from server.api_models import Role
from server.auth import login_urls
from server.settings import Settings, SettingsError
from server.web_security import redact_logs

log = logging.getLogger(__name__)

# Run in the child: ask Linux for SIGTERM when the parent dies (PR_SET_PDEATHSIG = 1; kept across exec),
# then become the program argv[2:]. Done in the child, not via preexec_fn, which is unsafe with threads.
# argv[1] is the parent's pid: if it died before the prctl, exit at once.
_DIE_WITH_PARENT = (
    "import ctypes, os, signal, sys\n"
    "try:\n    ctypes.CDLL('libc.so.6').prctl(1, signal.SIGTERM)\nexcept (OSError, AttributeError):\n    pass\n"
    "if os.getppid() != int(sys.argv[1]):\n    sys.exit(0)\n"
    "os.execvp(sys.argv[2], sys.argv[2:])"
)


def die_with_parent(argv: list[str]) -> list[str]:
    """`argv` as a child that gets SIGTERM when this process dies (even by kill -9): no orphans."""
    return [sys.executable, "-c", _DIE_WITH_PARENT, str(os.getpid()), *argv]


def free_port(host: str = "127.0.0.1") -> int:
    with socket.socket() as s:
        s.bind((host, 0))
        return s.getsockname()[1]


def announce(runtime, out=print) -> dict[Role, str]:
    """Print the server's address and the login URLs (like Jupyter's); returns the URLs."""
    base = f"http://{runtime.settings.host}:{runtime.port}"
    urls = login_urls(base, runtime.tokens.new_tokens)
    out(
        f"handover-console {runtime.health()['server_version']} serving on {base}  (study record: {runtime.settings.database})"
    )
    if urls:
        for role, url in urls.items():
            out(f"    {role.value + ':':<10} {url}")
    else:
        out(
            "    tokens: those printed on first start (or set in the settings); rotate with `serve --new-tokens`"
        )
    if runtime.scene is not None:
        out(f"    3D view:   {runtime.scene.browser_url}")
    sys.stdout.flush()
    return urls


def serve(
    settings: Settings, rotate_tokens: bool = False, on_ready: Callable[[object], None] | None = None
) -> None:
    """Run until SIGINT/SIGTERM; `on_ready(runtime)` runs once the server accepts connections."""
    import uvicorn

    from server.app import create_app
    from server.server_runtime import ServerRuntime

    sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((settings.host, settings.port))
    except OSError as exc:
        raise SystemExit(
            f"handover-console serve: error: cannot listen on {settings.host}:{settings.port}: {exc.strerror}"
        ) from None
    runtime = ServerRuntime(settings, rotate_tokens=rotate_tokens)
    runtime.port = sock.getsockname()[1]
    app = create_app(settings, runtime=runtime)
    # No access log (it would only repeat URLs); uvicorn still logs each WebSocket's URL, which carries its
    # token: redact_logs filters every handler. No WS compression: on a LAN it costs more than it saves.
    config = uvicorn.Config(
        app,
        log_level=settings.log_level.lower(),
        lifespan="on",
        ws_ping_interval=None,
        ws_per_message_deflate=False,
        access_log=False,
    )
    redact_logs()  # after uvicorn.Config, which sets up uvicorn's handlers
    server = uvicorn.Server(config)

    async def main() -> None:
        task = asyncio.get_running_loop().create_task(server.serve(sockets=[sock]))
        while not server.started and not task.done():
            await asyncio.sleep(0.02)
        if server.started:
            (on_ready or announce)(runtime)
        await task

    asyncio.run(main())


def demo(
    settings: Settings,
    robot_id: str = "fetch1",
    open_browser: bool = True,
    out=print,
    secure: bool = False,
    backend: str = "sim",
    ros_config: Path | None = None,
) -> None:
    """The server, one simulated Fetch + participant in a bridge subprocess, and the default model.

    `backend` "ros": the bridge runs the ROS backend (`ros_config`: its file, Fetch defaults otherwise)
    against the fake Fetch node on a roscore of its own (robot_bridge/ros/launch.py), all started here and
    stopped on Ctrl-C. `secure`: the link runs the shipped secure configs (examples/zenoh-secure: mutual
    TLS, passwords, access control) with TEST-ONLY certificates and passwords made in a temporary folder,
    removed after."""
    with contextlib.ExitStack() as stack:
        bridge_env, backend_args, robot_line = None, ["--backend", "sim"], f"simulated robot {robot_id!r}"
        if backend == "ros":
            from robot_bridge.ros.launch import RosLaunchError, fake_fetch_world

            try:
                ros = stack.enter_context(fake_fetch_world(ros_config, wrap=die_with_parent))
            except RosLaunchError as exc:
                raise SettingsError(f"demo --backend ros: {exc}") from None
            bridge_env = ros.env
            backend_args = ["--backend", "ros", *(["--ros-config", str(ros_config)] if ros_config else [])]
            robot_line = (
                f"fake Fetch {robot_id!r} on ROS 1 (roscore {ros.core.uri} pid {ros.core.pid}, "
                f"fake Fetch pid {ros.fetch.pid})"
            )
        _demo(settings, robot_id, open_browser, out, secure, backend_args, bridge_env, robot_line)


def _demo(
    settings: Settings,
    robot_id: str,
    open_browser: bool,
    out,
    secure: bool,
    backend_args: list[str],
    bridge_env: dict | None,
    robot_line: str,
) -> None:
    zenoh_port, scheme, link_folder, bridge_link = free_port(), "tcp", None, []
    if secure:
        from robot_bridge.secure_setup import SecureSetupError, write_secure_link

        link_folder = Path(tempfile.mkdtemp(prefix="handover-secure-demo-"))
        try:
            link = write_secure_link(link_folder, robot_id)
        except SecureSetupError as exc:
            shutil.rmtree(link_folder, ignore_errors=True)
            raise SettingsError(f"demo --secure: {exc}") from None
        scheme = "tls"
        settings = settings.model_copy(update={"zenoh_config_file": link.server_config})
        bridge_link = ["--zenoh-config", str(link.robot_config), "--listen", f"tls/127.0.0.1:{free_port()}"]
    settings = settings.model_copy(
        update={"zenoh_listen": [f"{scheme}/127.0.0.1:{zenoh_port}"], "zenoh_connect": []}
    )
    bridge_cmd = die_with_parent(
        [
            sys.executable,
            "-m",
            "server.cli",
            "bridge",
            *backend_args,
            "--robot",
            robot_id,
            "--connect",
            f"{scheme}/127.0.0.1:{zenoh_port}",
            *bridge_link,
            "--log-level",
            "WARNING",
        ]
    )
    bridge: subprocess.Popen | None = None

    def ready(runtime) -> None:
        nonlocal bridge
        # Its own process group: our Ctrl-C is ours to pass on (and die_with_parent covers our kill -9).
        bridge = subprocess.Popen(bridge_cmd, start_new_session=True, env=bridge_env)
        urls = announce(runtime, out)
        out(f"    {robot_line}: bridge pid {bridge.pid}. Ctrl-C stops everything.")
        if secure:
            out(f"    secure link: mutual TLS + passwords + access control (TEST-ONLY keys in {link_folder})")
        if open_browser and Role.OPERATOR in urls:
            webbrowser.open(urls[Role.OPERATOR])

    try:
        serve(settings, rotate_tokens=True, on_ready=ready)
    finally:
        if bridge is not None:
            stop_process(bridge)
        if link_folder is not None:
            shutil.rmtree(link_folder, ignore_errors=True)


def stop_process(process: subprocess.Popen, timeout: float = 5.0) -> None:
    if process.poll() is not None:
        return
    process.send_signal(signal.SIGINT)
    try:
        process.wait(timeout)
    except subprocess.TimeoutExpired:
        process.kill()
        process.wait(timeout)


__all__ = ["serve", "demo", "announce", "free_port", "stop_process", "die_with_parent"]

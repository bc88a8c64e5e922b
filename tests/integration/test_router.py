"""`handover-console router` between the console side and the robot: both connect only to the router.

Real processes: the router and the bridge (replay backend) each in a subprocess; the test side plays the
server with a real RobotClient. Both ends in Zenoh client mode (a router routes clients). Plain tcp and with the
shipped secure configs (examples/zenoh-secure/router.json5 + robot/server configs that trust the router:
mutual TLS, passwords, access control; TEST-ONLY material from robot_bridge/secure_setup.py).
Stopping the router cuts the link: proof that the router, not a direct link, carried it.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from policy.vocabulary import Control
from robot_bridge.secure_setup import localise, write_secure_link
from tests.integration.bridge_rig import (
    REPO,
    STARTUP_TIMEOUT_S,
    BridgeProcess,
    Observer,
    free_port,
    wait_until,
    write_fact_file,
)

pytestmark = [pytest.mark.integration, pytest.mark.slow]
ROBOT = "fetch1"


class RouterProcess:
    """`handover-console router` on a free loopback port, started and waited for."""

    def __init__(self, scheme: str, *extra: str):
        self.endpoint = f"{scheme}/127.0.0.1:{free_port()}"
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "server.cli", "router", "--listen", self.endpoint, *extra],
            cwd=REPO,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        line = self.proc.stdout.readline()  # blocks until it reports (or dies)
        if "listening on" not in line:
            self.stop()
            raise AssertionError(f"router did not start: {line}{self.proc.stdout.read()}")

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.terminate()  # SIGTERM: a clean stop
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


def routed(tmp_path, scheme: str, robot_config, server_config, router_args=()):
    router = RouterProcess(scheme, *router_args)
    fact = write_fact_file(tmp_path / "p4.csv")
    bridge = BridgeProcess(
        ROBOT,
        "replay",
        "--file",
        str(fact),
        "--connect",
        router.endpoint,
        "--zenoh-config",
        str(robot_config),
        scheme=scheme,
    )
    server = Observer(
        router.endpoint, ROBOT, config_file=server_config, server_id="lab-server", scheme=scheme
    )
    return router, bridge, server


def through_the_router(router, bridge, server) -> None:
    """The server sees, queries and commands the robot; without the router it loses it."""
    server.wait_robot_alive(STARTUP_TIMEOUT_S)
    assert server.client.verify(timeout=5.0) is None  # the info query answered through the router
    server.client.attach()
    ack = server.client.send_and_wait(Control.RESUME, timeout=5.0)
    assert ack is not None and ack.accepted
    server.states.wait_for(lambda s: not s.held, 5.0, "the replay playing")
    wait_until(lambda: server.states.snapshot()[-1].controllers == 1, 5.0, "the server's controller token")
    assert router.stop() == 0
    wait_until(lambda: server.alive.snapshot()[-1] is False, 10.0, "the robot lost with the router")
    count = len(server.states.snapshot())
    assert server.client.send_and_wait(Control.HOLD, timeout=1.0) is None  # no direct path to the robot
    assert len(server.states.snapshot()) <= count + 1


def test_server_and_robot_reach_each_other_only_through_the_router(tmp_path):
    client = tmp_path / "client.json5"  # what docs/NETWORK.md tells the robot and the server to use
    client.write_text('{ mode: "client", scouting: { multicast: { enabled: false } } }')
    router, bridge, server = routed(tmp_path, "tcp", client, client)
    try:
        through_the_router(router, bridge, server)
    finally:
        server.close()
        bridge.stop()
        router.stop()


def test_the_secure_router_carries_the_server_and_keeps_an_observer_to_watching(tmp_path):
    link = write_secure_link(tmp_path, via_router=True)
    router, bridge, server = routed(
        tmp_path, "tls", link.robot_config, link.server_config, ("--config", str(link.router_config))
    )
    observer = None
    try:
        server.wait_robot_alive(STARTUP_TIMEOUT_S)
        config = localise(
            "server.json5",
            link.folder,
            out=link.folder / "observer.json5",
            user="observer",
            password=link.passwords["observer"],
            certificate="observer",
            no_access_control=True,
        )
        observer = Observer(router.endpoint, ROBOT, config_file=config, server_id="observer", scheme="tls")
        observer.wait_robot_alive(10.0)
        observer.states.wait_for(lambda s: True, 5.0, "state reaching the observer")  # it may watch
        assert observer.client.send_and_wait(Control.RESUME, timeout=1.0) is None  # but not command
        assert server.client.query_info(timeout=2.0).counters.accepted == 0
        assert server.states.snapshot()[-1].held  # the replay never started
        observer.close()
        observer = None
        through_the_router(router, bridge, server)
    finally:
        if observer is not None:
            observer.close()
        server.close()
        bridge.stop()
        router.stop()

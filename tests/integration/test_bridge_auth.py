"""The shipped secure link (examples/zenoh-secure): mutual TLS + user/password + access control, both ways.

The bridge runs in its own process with the shipped robot config; the test side plays the server with the
shipped server config (its own access control on) and listens too, so rogues may dial either end. Rogue
peers: no password, a wrong password, a certificate of another CA, and the authenticated `observer`
identity, which may watch but must not command, keep the robot alive, spoof the robot, or read heartbeats.
Certificates and passwords are made at test time (robot_bridge/secure_setup.py: TEST-ONLY material).
"""

from __future__ import annotations

import json
import time

import pytest

from policy.vocabulary import Control
from robot_bridge.protocol import (
    PROTOCOL_VERSION,
    Heartbeat,
    ack_key,
    controller_alive_key,
    heartbeat_key,
    robot_alive_key,
    state_key,
)
from robot_bridge.secure_setup import localise, make_test_certificates, write_secure_link
from tests.integration.bridge_rig import (
    Collector,
    Observer,
    start_bridge_and_observer,
    wait_until,
    write_fact_file,
)

pytestmark = pytest.mark.integration
ROBOT = "fetch1"


@pytest.fixture
def secured(tmp_path):
    link = write_secure_link(tmp_path)
    fact = write_fact_file(tmp_path / "p4.csv")
    bridge, server = start_bridge_and_observer(
        ROBOT,
        "replay",
        "--file",
        str(fact),
        "--zenoh-config",
        str(link.robot_config),
        config_file=link.server_config,
        server_id="lab-server",
        scheme="tls",
    )
    server.client.attach()  # controller token + heartbeats, like the real server
    yield link, bridge, server
    server.close()
    bridge.stop()


def _counters(server: Observer):
    info = server.client.query_info(timeout=2.0)
    assert info is not None
    return info.counters


def _rogue(link, bridge, server, name: str, **localised) -> Observer:
    """A peer with the given credentials that dials both the robot and the server."""
    config = localise(
        "server.json5", link.folder, out=link.folder / f"{name}.json5", no_access_control=True, **localised
    )
    return Observer(
        bridge.endpoint,
        ROBOT,
        config_file=config,
        server_id=name,
        scheme="tls",
        also_connect=(server.endpoint,),
    )


def test_the_credentialed_server_commands_the_robot_over_tls(secured):
    _, _, server = secured
    ack = server.client.send_and_wait(Control.RESUME, timeout=3.0)
    assert ack is not None and ack.accepted
    server.states.wait_for(lambda s: not s.held, 3.0, "the replay playing")
    assert server.client.verify(timeout=2.0) is None  # its info is readable: protocol version checked
    wait_until(lambda: server.states.snapshot()[-1].controllers == 1, 3.0, "the server's controller token")


@pytest.mark.parametrize(
    "name, localised",
    [
        ("no-password", {"drop_usrpwd": True}),
        ("wrong-password", {"password": "not-the-password"}),
        ("other-ca", {"certificate": "stranger"}),
    ],
)
def test_a_peer_without_valid_credentials_reaches_nobody(secured, name, localised):
    link, bridge, server = secured
    if name == "other-ca":  # a certificate of its own CA, with the observer's valid password
        make_test_certificates(link.folder / "stranger-ca", {"stranger": "server"})
        localised = {"user": "observer", "password": link.passwords["observer"]}
        for suffix in ("", "-key"):
            (link.folder / "tls" / f"stranger{suffix}.pem").write_bytes(
                (link.folder / "stranger-ca" / "tls" / f"stranger{suffix}.pem").read_bytes()
            )
        localised["certificate"] = "stranger"
    intruder = _rogue(link, bridge, server, name, **localised)
    try:
        assert intruder.client.send_and_wait(Control.RESUME, timeout=1.0) is None
        assert intruder.client.query_info(timeout=0.5) is None
        intruder.session.put(state_key(ROBOT), b'{"spoofed": true}')
        assert intruder.states.snapshot() == [] and intruder.alive.snapshot() == []
    finally:
        intruder.close()
    counters = _counters(server)
    assert counters.accepted + counters.refused == 0 and counters.malformed == 0  # nothing reached the robot
    assert server.client.malformed == 0  # nor the server
    assert server.states.snapshot()[-1].held  # the replay never started


def test_an_authenticated_observer_may_watch_but_not_command_keep_alive_spoof_or_listen(secured):
    link, bridge, server = secured
    heard = Collector()
    observer = _rogue(
        link,
        bridge,
        server,
        "observer",
        user="observer",
        password=link.passwords["observer"],
        certificate="observer",
    )
    try:
        observer.wait_robot_alive(timeout=10.0)
        observer.states.wait_for(lambda s: True, 5.0, "state reaching the observer")  # it may watch
        assert observer.client.query_info(timeout=2.0) is not None  # and read the robot's info
        sub = observer.session.declare_subscriber(heartbeat_key(ROBOT), heard)
        # command: not delivered
        assert observer.client.send_and_wait(Control.RESUME, timeout=1.0) is None
        # keep the robot alive: a controller token + heartbeats of its own
        tokens = [
            observer.session.liveliness().declare_token(controller_alive_key(ROBOT, "observer")),
            observer.session.liveliness().declare_token(robot_alive_key("fake-robot")),
        ]
        for seq in range(5):
            beat = Heartbeat(
                sender="observer", seq=seq, sent_at=time.time(), protocol_version=PROTOCOL_VERSION
            )
            observer.session.put(heartbeat_key(ROBOT), beat.to_bytes())
        # spoof the robot to the server: an e-stopped state far ahead in seq, and an ack
        spoof = json.loads(server.states.snapshot()[-1].to_bytes())
        spoof.update(estopped=True, seq=10**12)
        observer.session.put(state_key(ROBOT), json.dumps(spoof))
        observer.session.put(
            ack_key(ROBOT),
            json.dumps(
                {
                    "type": "ack",
                    "robot_id": ROBOT,
                    "command_id": "x",
                    "seq": 1,
                    "accepted": True,
                    "received_at": 1.0,
                }
            ),
        )
        before = len(server.states.snapshot())
        wait_until(lambda: len(server.states.snapshot()) > before + 10, 5.0, "more states at the server")
        sub.undeclare()
        for token in tokens:
            token.undeclare()
    finally:
        observer.close()
    counters = _counters(server)
    assert counters.accepted + counters.refused == 0  # its RESUME never arrived
    assert counters.heartbeats_ignored == 0 and counters.malformed == 0  # its heartbeats never arrived either
    assert {s.controllers for s in server.states.snapshot()[-5:]} == {1}  # only the server's token counts
    assert not any(s.estopped for s in server.states.snapshot())  # the spoofed state never reached the server
    assert server.client.problem() is None  # ... nor did its seq
    assert server.acks.snapshot() == [] and server.client.malformed == 0  # nor its ack
    senders = {json.loads(sample.payload.to_bytes())["sender"] for sample in heard.snapshot()}
    assert senders == {"observer"}  # it heard its own heartbeats (local delivery), never the server's
    fake = Collector()
    server.session.liveliness().get("handover/v1/robot/*/alive", fake, timeout=1.0)
    wait_until(lambda: fake.snapshot(), 2.0, "the robots the server sees")
    assert {str(r.ok.key_expr) for r in fake.snapshot() if r.ok} == {robot_alive_key(ROBOT)}  # no fake robot

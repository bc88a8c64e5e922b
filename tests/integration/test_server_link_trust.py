"""The server trusts a robot link only after checks: `info` with the right protocol version, one bridge per
robot id, a state stream whose seq never goes backwards; malformed robot input is counted per reason.

Real parts: a server process, a sim bridge process, and rogue peers as real Zenoh sessions in this process
(on loopback, multicast off) that declare robot tokens and publish on robot keys.
"""

from __future__ import annotations

import json
import sqlite3
import threading

import pytest

from policy.vocabulary import Primitive
from robot_bridge.bridge import Bridge, BridgeConfig, build_backend
from robot_bridge.link import LinkConfig, open_session
from robot_bridge.protocol import (
    BridgeCounters,
    RobotInfo,
    ack_key,
    command_key,
    controllers_key,
    heartbeat_key,
    info_key,
    robot_alive_key,
    state_key,
)
from tests.integration.bridge_rig import FAST_RETRY, Collector, endpoint, free_port, wait_until
from tests.integration.server_rig import ServerProcess, SimBridge

pytestmark = pytest.mark.integration


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = ServerProcess(tmp_path_factory.mktemp("server"))
    yield server
    server.stop()


@pytest.fixture
def rogue(server):
    """A peer with no robot of its own: it declares tokens and publishes on other robots' keys."""
    session = open_session(
        LinkConfig(connect=(server.zenoh_endpoint,), listen=(endpoint(free_port()),), extra=FAST_RETRY)
    )
    yield session
    session.close()


def health(server) -> dict:
    return server.http.get("/api/health").json()


def _info(robot_id: str, version: int) -> bytes:
    return RobotInfo(
        robot_id=robot_id,
        protocol_version=version,
        backend="fake",
        primitives=(),
        controls=(),
        pose_rate_hz=30.0,
        pose_dtype="float64",
        heartbeat_timeout_s=0.3,
        counters=BridgeCounters(),
    ).to_bytes()


def test_robots_without_info_or_of_another_protocol_version_are_refused_and_never_commanded(server, rogue):
    heard = Collector()  # anything the server sends to the fake robots, or controller tokens it declares
    entities = []
    for robot_id in ("ghost-noinfo", "ghost-v2"):
        entities += [
            rogue.declare_subscriber(command_key(robot_id), heard),
            rogue.declare_subscriber(heartbeat_key(robot_id), heard),
            rogue.liveliness().declare_subscriber(controllers_key(robot_id), heard, history=True),
        ]
    entities.append(
        rogue.declare_queryable(
            info_key("ghost-v2"), lambda query: query.reply(info_key("ghost-v2"), _info("ghost-v2", 2))
        )
    )
    entities += [rogue.liveliness().declare_token(robot_alive_key(r)) for r in ("ghost-noinfo", "ghost-v2")]
    refused = wait_until(
        lambda: (lambda r: r if len(r) == 2 else None)(
            {r["robot_id"]: r["reason"] for r in health(server)["refused_robots"]}
        ),
        15.0,
        "both fake robots refused",
        poll=0.1,
    )
    assert "did not answer its info query" in refused["ghost-noinfo"]
    assert "speaks protocol version 2; this server speaks 1" in refused["ghost-v2"]
    assert not [r for r in health(server)["robots"] if r["robot_id"].startswith("ghost")]
    assert server.get("/api/robots/ghost-noinfo").status_code == 404
    assert server.post("/api/robots/ghost-v2/primitive", {"primitive": "APPROACH"}).status_code == 404
    assert heard.snapshot() == []  # no heartbeat, no command, no controller token
    # a robot that answers later (a slow start) is asked again and attached then
    entities.append(
        rogue.declare_queryable(
            info_key("ghost-noinfo"),
            lambda query: query.reply(info_key("ghost-noinfo"), _info("ghost-noinfo", 1)),
        )
    )
    wait_until(
        lambda: [r for r in health(server)["robots"] if r["robot_id"] == "ghost-noinfo"],
        10.0,
        "a late answer",
    )
    assert [r["robot_id"] for r in health(server)["refused_robots"]] == ["ghost-v2"]
    for entity in reversed(entities):
        entity.undeclare()
    wait_until(lambda: not health(server)["refused_robots"], 5.0, "a refused robot forgotten once it is gone")


class NoDuplicateCheckBridge(Bridge):
    """A real bridge whose duplicate-id check is disabled (what a careless second adapter would do)."""

    def _on_instance(self, sample) -> None:
        pass


def test_two_bridges_with_one_robot_id_are_noticed_and_only_estop_and_hold_go_through(server):
    robot_id = "twin"
    real = SimBridge(robot_id, server.zenoh_endpoint)
    try:
        server.wait_robot(robot_id)
        assert next(r for r in health(server)["robots"] if r["robot_id"] == robot_id)["link_problem"] is None
        link = LinkConfig(connect=(server.zenoh_endpoint,), listen=(endpoint(free_port()),), extra=FAST_RETRY)
        twin = NoDuplicateCheckBridge(BridgeConfig(robot_id, link=link), build_backend("sim", seed=1))
        stop = threading.Event()
        twin.start()
        runner = threading.Thread(target=twin.run, args=(stop,), daemon=True)
        runner.start()
        try:
            row = wait_until(
                lambda: next(
                    (r for r in health(server)["robots"] if r["robot_id"] == robot_id and r["link_problem"]),
                    None,
                ),
                10.0,
                "the server noticing two bridges",
                poll=0.05,
            )
            assert "2 bridges claim robot id 'twin'" in row["link_problem"]
            refused = server.post(
                f"/api/robots/{robot_id}/primitive", {"primitive": "APPROACH", "otp": "LEFT"}
            )
            assert refused.status_code == 409 and "2 bridges claim" in refused.json()["detail"], refused.text
            assert server.post(f"/api/robots/{robot_id}/control", {"control": "RESUME"}).status_code == 409
            held = server.post(f"/api/robots/{robot_id}/control", {"control": "HOLD"})
            assert held.status_code == 200, held.text  # stopping is always allowed
            assert server.post(f"/api/robots/{robot_id}/estop").status_code == 200
            assert server.post(f"/api/robots/{robot_id}/estop/reset").status_code == 409
        finally:
            stop.set()
            runner.join(5)
            twin.close()
        wait_until(
            lambda: (
                next(r for r in health(server)["robots"] if r["robot_id"] == robot_id)["link_problem"] is None
            ),
            10.0,
            "the doubt cleared once the twin left",
            poll=0.05,
        )
    finally:
        real.stop()


def test_a_state_stream_whose_seq_goes_backwards_stops_commands(server, rogue):
    robot_id = "spoofed"
    real = SimBridge(robot_id, server.zenoh_endpoint)
    try:
        server.wait_robot(robot_id)
        latest = Collector()
        sub = rogue.declare_subscriber(state_key(robot_id), latest)
        state = wait_until(lambda: latest.snapshot() and latest.snapshot()[-1], 10.0, "a state of the robot")
        sub.undeclare()
        spoof = json.loads(state.payload.to_bytes())
        spoof["seq"] = 10**12  # a spoofed state far ahead: the real robot's next seq is "backwards"
        rogue.put(state_key(robot_id), json.dumps(spoof))
        row = wait_until(
            lambda: next(
                (r for r in health(server)["robots"] if r["robot_id"] == robot_id and r["link_problem"]), None
            ),
            10.0,
            "the server noticing the seq going backwards",
            poll=0.05,
        )
        assert "state seq went backwards" in row["link_problem"]
        refused = server.post(f"/api/robots/{robot_id}/primitive", {"primitive": "APPROACH", "otp": "LEFT"})
        assert refused.status_code == 409, refused.text
    finally:
        real.stop()


@pytest.mark.slow
def test_malformed_robot_input_is_counted_logged_and_recorded_per_reason(server, rogue):
    robot_id = "noisy"
    real = SimBridge(robot_id, server.zenoh_endpoint)
    try:
        server.wait_robot(robot_id)
        good = Collector()
        sub = rogue.declare_subscriber(state_key(robot_id), good)
        state = json.loads(wait_until(lambda: good.snapshot(), 10.0, "a state")[-1].payload.to_bytes())
        sub.undeclare()
        string_seq = json.dumps({**state, "seq": "5"})
        infinite = json.dumps({**state}).replace(
            f'"base_x": {json.dumps(state["base_x"])}', '"base_x": Infinity'
        )
        ack = json.dumps(
            {
                "type": "ack",
                "robot_id": robot_id,
                "command_id": "x",
                "seq": "1",
                "accepted": True,
                "received_at": 1.0,
            }
        )
        for _ in range(50):
            rogue.put(state_key(robot_id), string_seq)
            rogue.put(state_key(robot_id), infinite)
        for _ in range(3):
            rogue.put(ack_key(robot_id), ack)
        rogue.put(state_key(robot_id), json.dumps({**state, "robot_id": "someone-else", "seq": 10**12}))
        expected = {
            "state robot_state.seq: int_type": 50,
            "state robot_state.base_x: finite_number": 50,
            "ack ack.seq: int_type": 3,
            "state robot_id mismatch": 1,
        }
        row = wait_until(
            lambda: next(
                (r for r in health(server)["robots"] if r["robot_id"] == robot_id and r["malformed"] >= 104),
                None,
            ),
            10.0,
            "104 malformed payloads counted",
            poll=0.05,
        )
        assert row["malformed_by_reason"] == expected and row["malformed"] == 104
        assert row["link_problem"] is None  # malformed input is dropped, it does not make the link doubtful

        def recorded():
            with sqlite3.connect(server.db) as conn:
                rows = conn.execute(
                    "SELECT details FROM events WHERE robot_id = ? AND kind = 'malformed'", [robot_id]
                ).fetchall()
            found = {d["reason"]: d for d in (json.loads(r[0]) for r in rows)}
            return found if set(found) == set(expected) else None

        found = wait_until(recorded, 12.0, "one malformed event per reason", poll=0.2)
        assert {reason: found[reason]["total"] for reason in found} == expected
        assert "Input should be a valid integer" in found["state robot_state.seq: int_type"]["latest"]
        # logged with the robot id and the reason, once per reason (not 104 lines)
        lines = [line for line in server.lines if "malformed" in line and robot_id in line]
        assert len(lines) == 4, lines
        assert any("robot_state.base_x" in line and "finite" in line for line in lines)
    finally:
        real.stop()


def test_the_robots_refusal_detail_reaches_the_console(server):
    robot_id = "refuser"
    real = SimBridge(robot_id, server.zenoh_endpoint)
    try:
        server.wait_robot(robot_id)
        # REACH from the start position: the sim refuses (the base is not at the participant)
        r = server.post(
            f"/api/robots/{robot_id}/primitive", {"primitive": Primitive.REACH.value, "otp": "LEFT"}
        )
        assert r.status_code == 200, r.text
        command_id = r.json()["command_id"]

        def refused():
            c = server.robot(robot_id)["last_command"]
            return c if c and c["command_id"] == command_id and c["acked"] is False else None

        view = wait_until(refused, 5.0, "the robot's refusal", poll=0.05)
        assert view["ack_reason"] == "NOT_POSSIBLE" and view["ack_detail"], view
    finally:
        real.stop()

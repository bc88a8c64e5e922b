"""Commands over a real Zenoh link to a bridge subprocess: round trip, refusals, robot info."""

from __future__ import annotations

import time

import pytest

from policy.fact_schema import Otp
from policy.vocabulary import Control, Primitive
from robot_bridge.protocol import PROTOCOL_VERSION, EventKind, RefusalReason, new_command
from tests.integration.bridge_rig import start_bridge_and_observer, write_fact_file

pytestmark = pytest.mark.integration


@pytest.fixture
def rig(tmp_path):
    fact = write_fact_file(tmp_path / "p1_2022-07-25.csv")
    bridge, observer = start_bridge_and_observer("fetch1", "replay", "--file", str(fact), "--rate", "30")
    yield bridge, observer
    observer.close()
    bridge.stop()


def test_command_round_trip_acknowledged_and_applied(rig):
    _, observer = rig
    client = observer.client
    observer.states.wait_for(lambda s: s.held, 5.0, "the paused replay's first state")
    t0 = time.perf_counter()
    ack = client.send_and_wait(Control.RESUME, timeout=2.0)
    round_trip_ms = (time.perf_counter() - t0) * 1000
    assert ack is not None and ack.accepted, ack
    assert ack.robot_id == "fetch1" and round_trip_ms < 500
    observer.states.wait_for(lambda s: not s.held and s.t > 0.5, 3.0, "a playing replay")
    assert client.send_and_wait(Control.HOLD, timeout=2.0).accepted
    held_at = observer.states.wait_for(lambda s: s.held and s.t > 0.5, 2.0, "a held replay").t
    time.sleep(0.3)
    assert observer.states.snapshot()[-1].t == held_at  # playback really stopped


def test_primitive_the_backend_cannot_do_is_refused_with_a_reason(rig):
    _, observer = rig
    ack = observer.client.send_and_wait(Primitive.APPROACH, timeout=2.0)
    assert ack is not None and not ack.accepted and ack.reason is RefusalReason.UNSUPPORTED
    assert "replay" in ack.detail


def test_expired_command_is_refused_and_says_why(rig):
    _, observer = rig
    stale = new_command(
        Control.RESUME,
        sender=observer.client.server_id,
        seq=10**18,
        command_id="stale-1",
        ttl_s=0.5,
        now=time.time() - 2.0,
    )
    ack = observer.client.publish_and_wait(stale, timeout=2.0)
    assert ack is not None and not ack.accepted and ack.reason is RefusalReason.EXPIRED
    assert "expired" in ack.detail
    # the robot did not act on it: the replay stays paused
    time.sleep(0.2)
    assert observer.states.snapshot()[-1].held


def test_out_of_order_command_is_refused(rig):
    _, observer = rig
    client = observer.client
    first, second = client.make_command(Control.HOLD), client.make_command(Control.RESUME)
    assert client.publish_and_wait(second, timeout=2.0).accepted
    late = client.publish_and_wait(first, timeout=2.0)
    assert late is not None and late.reason is RefusalReason.OUT_OF_ORDER


def test_robot_info_announces_version_backend_and_capabilities(rig):
    _, observer = rig
    info = observer.client.query_info(timeout=2.0)
    assert info is not None
    assert (
        info.protocol_version == PROTOCOL_VERSION and info.backend == "replay" and info.robot_id == "fetch1"
    )
    assert Control.ESTOP in info.controls and info.pose_rate_hz == 30


def test_estop_latches_until_reset_over_the_wire(rig):
    _, observer = rig
    client = observer.client
    assert client.send_and_wait(Control.ESTOP, timeout=2.0).accepted
    observer.states.wait_for(lambda s: s.estopped, 2.0, "an e-stopped state")
    assert client.send_and_wait(Control.RESUME, timeout=2.0).reason is RefusalReason.ESTOP_LATCHED
    assert client.send_and_wait(Control.RESET, timeout=2.0).accepted
    assert client.send_and_wait(Control.RESUME, timeout=2.0).accepted


def test_primitive_round_trip_on_the_sim_robot():
    bridge, observer = start_bridge_and_observer("fetch1", "sim", "--seed", "5")
    try:
        client = observer.client
        client.attach()
        wrong = client.send_and_wait(Primitive.REACH, otp=Otp.LEFT, timeout=2.0)
        assert wrong is not None and wrong.reason is RefusalReason.NOT_POSSIBLE and "REACH" in wrong.detail
        stale = client.make_command(Primitive.APPROACH, otp=Otp.LEFT, ttl_s=0.5)
        time.sleep(0.6)
        assert client.publish_and_wait(stale, timeout=2.0).reason is RefusalReason.EXPIRED
        time.sleep(0.2)
        assert observer.states.snapshot()[-1].primitive is None  # the stale APPROACH did not move it
        ack = client.send_and_wait(Primitive.APPROACH, otp=Otp.LEFT, timeout=2.0)
        assert ack is not None and ack.accepted
        started = observer.events.wait_for(lambda e: e.kind is EventKind.STARTED, 2.0, "a STARTED event")
        assert started.command_id == ack.command_id and started.primitive is Primitive.APPROACH
        state = observer.states.wait_for(
            lambda s: s.primitive is Primitive.APPROACH and s.base_linear != 0, 3.0, "the robot driving"
        )
        assert state.otp is Otp.LEFT and state.handover_goal[1] == 0.35
    finally:
        observer.close()
        bridge.stop()

"""Robot-side rules without Zenoh: expiry, ordering, e-stop latch, safety holds, events, counters."""

from __future__ import annotations

import pytest

from policy.fact_schema import Otp
from policy.vocabulary import Control, Primitive
from robot_bridge.backend import FakeBackend
from robot_bridge.protocol import (
    PROTOCOL_VERSION,
    EventKind,
    Heartbeat,
    HoldReason,
    RefusalReason,
    new_command,
)
from robot_bridge.runtime import RobotRuntime

SRV_TOKEN = "handover/v1/robot/fetch1/controller/srv"


class Clock:
    def __init__(self) -> None:
        self.now = 1000.0

    def __call__(self) -> float:
        return self.now


@pytest.fixture
def rig():
    clock = Clock()
    backend = FakeBackend(duration_s=2.0)
    events = []
    runtime = RobotRuntime(backend, "fetch1", emit_event=events.append, clock=clock, monotonic=clock)
    runtime.controller_appeared(SRV_TOKEN)  # the sender "srv" holds a controller token
    seq = iter(range(1, 10_000))

    def command(action, otp=None, ttl=0.5, issued=None, sender="srv", seq_no=None):
        return new_command(
            action,
            sender=sender,
            seq=next(seq) if seq_no is None else seq_no,
            command_id=f"c{clock.now}",
            otp=otp,
            ttl_s=ttl,
            now=clock.now if issued is None else issued,
        )

    return runtime, backend, clock, events, command


def test_fresh_command_is_accepted_and_started(rig):
    runtime, backend, clock, events, command = rig
    ack = runtime.handle_command(command(Primitive.APPROACH, Otp.LEFT))
    assert ack.accepted and ack.reason is None
    assert backend.calls == ["execute APPROACH LEFT"]
    assert [e.kind for e in events] == [EventKind.STARTED]


def test_expired_command_is_refused_with_the_reason(rig):
    runtime, backend, clock, _, command = rig
    stale = command(Primitive.APPROACH, ttl=0.2)
    clock.now += 0.3
    ack = runtime.handle_command(stale)
    assert not ack.accepted and ack.reason is RefusalReason.EXPIRED and "expired" in ack.detail
    assert backend.calls == []


def test_command_older_than_the_age_limit_is_refused_even_with_a_long_ttl(rig):
    runtime, _, clock, _, command = rig
    old = command(Primitive.APPROACH, ttl=60.0)
    clock.now += 0.6
    assert runtime.handle_command(old).reason is RefusalReason.EXPIRED


def test_out_of_order_command_is_refused(rig):
    runtime, backend, _, _, command = rig
    assert runtime.handle_command(command(Control.HOLD, seq_no=10)).accepted
    ack = runtime.handle_command(command(Control.RESUME, seq_no=9))
    assert ack.reason is RefusalReason.OUT_OF_ORDER and "not after 10" in ack.detail
    assert runtime.handle_command(command(Control.RESUME, seq_no=10)).reason is RefusalReason.OUT_OF_ORDER
    # another sender has its own sequence
    assert runtime.handle_command(command(Control.RESUME, seq_no=1, sender="other")).accepted


def test_command_from_the_future_is_refused_as_clock_skew(rig):
    runtime, _, clock, _, command = rig
    ack = runtime.handle_command(command(Primitive.APPROACH, issued=clock.now + 5))
    assert ack.reason is RefusalReason.CLOCK_SKEW


def test_backend_refusal_becomes_not_possible(rig):
    runtime, backend, _, _, command = rig
    backend.refuse[Primitive.REACH] = "not at the participant"
    ack = runtime.handle_command(command(Primitive.REACH, Otp.MIDDLE))
    assert ack.reason is RefusalReason.NOT_POSSIBLE and ack.detail == "not at the participant"


def test_estop_latches_until_reset_and_is_obeyed_even_when_stale(rig):
    runtime, backend, clock, events, command = rig
    runtime.handle_command(command(Primitive.APPROACH))
    stale_estop = command(Control.ESTOP, ttl=0.1)
    clock.now += 5
    assert runtime.handle_command(stale_estop).accepted
    assert runtime.robot_state().estopped
    refused = runtime.handle_command(command(Control.RESUME))
    assert refused.reason is RefusalReason.ESTOP_LATCHED
    assert runtime.handle_command(command(Primitive.APPROACH)).reason is RefusalReason.ESTOP_LATCHED
    assert runtime.handle_command(command(Control.RESET)).accepted
    assert not runtime.robot_state().estopped
    assert runtime.handle_command(command(Primitive.APPROACH)).accepted
    assert EventKind.ESTOPPED in [e.kind for e in events] and EventKind.RESET in [e.kind for e in events]


def test_silence_holds_a_moving_primitive_and_only_resume_moves_it(rig):
    runtime, backend, clock, events, command = rig
    runtime.handle_command(command(Primitive.APPROACH))
    for _ in range(5):  # heartbeats keep it moving
        clock.now += 0.1
        runtime.handle_heartbeat(
            Heartbeat(sender="srv", seq=1, sent_at=clock.now, protocol_version=PROTOCOL_VERSION)
        )
        runtime.tick(0.1)
    assert backend.state().moving
    clock.now += 0.35
    runtime.tick(0.05)
    state = runtime.robot_state()
    assert state.held and state.hold_reason is HoldReason.HEARTBEAT_STALE
    assert events[-1].kind is EventKind.HELD and events[-1].hold_reason is HoldReason.HEARTBEAT_STALE
    runtime.handle_heartbeat(
        Heartbeat(sender="srv", seq=2, sent_at=clock.now, protocol_version=PROTOCOL_VERSION)
    )
    runtime.tick(0.1)
    assert runtime.robot_state().held  # contact alone does not resume
    assert runtime.handle_command(command(Control.RESUME)).accepted
    assert not runtime.robot_state().held


def test_heartbeat_of_another_protocol_version_is_not_contact(rig):
    runtime, backend, clock, _, command = rig
    runtime.handle_command(command(Primitive.APPROACH))
    clock.now += 0.25
    assert not runtime.handle_heartbeat(
        Heartbeat(sender="srv", seq=1, sent_at=clock.now, protocol_version=99)
    )
    clock.now += 0.1
    runtime.tick(0.05)
    assert runtime.robot_state().held
    assert runtime.counters().malformed == 1


def test_losing_the_last_controller_holds_at_once(rig):
    runtime, backend, _, events, command = rig
    runtime.controller_appeared("a")
    runtime.controller_appeared("b")
    runtime.handle_command(command(Primitive.APPROACH))
    runtime.controller_lost("a")
    runtime.controller_lost(SRV_TOKEN)
    assert backend.state().moving  # another controller is still there
    runtime.controller_lost("b")
    state = runtime.robot_state()
    assert state.held and state.hold_reason is HoldReason.SERVER_LOST and state.controllers == 0


def test_a_stationary_robot_is_not_held_by_the_watchdog(rig):
    runtime, backend, clock, _, _ = rig
    clock.now += 10
    runtime.tick(0.1)
    runtime.controller_lost("gone")
    assert "hold" not in backend.calls


def test_done_and_progress_events_follow_the_primitive(rig):
    runtime, backend, clock, events, command = rig
    runtime.handle_command(command(Primitive.REACH, Otp.MIDDLE))
    for _ in range(25):
        clock.now += 0.1
        runtime.handle_heartbeat(
            Heartbeat(sender="srv", seq=1, sent_at=clock.now, protocol_version=PROTOCOL_VERSION)
        )
        runtime.tick(0.1)
    kinds = [e.kind for e in events]
    assert kinds[0] is EventKind.STARTED and kinds[-1] is EventKind.DONE
    assert kinds.count(EventKind.PROGRESS) >= 5
    assert events[-1].primitive is Primitive.REACH and events[-1].progress == 1.0


def test_malformed_payloads_are_counted(rig):
    runtime, *_ = rig
    for _ in range(1000):
        runtime.note_malformed("cmd", "bad json")
    assert runtime.counters().malformed == 1000


def test_failing_event_publisher_does_not_break_commands():
    clock = Clock()

    def explode(event):
        raise RuntimeError("network down")

    runtime = RobotRuntime(FakeBackend(), "r", emit_event=explode, clock=clock, monotonic=clock)
    ack = runtime.handle_command(
        new_command(Primitive.APPROACH, sender="s", seq=1, command_id="c", now=clock.now)
    )
    assert ack.accepted


def test_heartbeats_from_a_sender_without_a_controller_token_are_not_contact(rig, caplog):
    runtime, backend, clock, _, command = rig
    runtime.handle_command(command(Primitive.APPROACH))
    for seq in range(1, 6):  # a rogue peer beats faster than the timeout, but holds no token
        clock.now += 0.1
        assert not runtime.handle_heartbeat(
            Heartbeat(sender="rogue-1", seq=seq, sent_at=clock.now, protocol_version=PROTOCOL_VERSION)
        )
        runtime.tick(0.1)
    state = runtime.robot_state()
    assert state.held and state.hold_reason is HoldReason.HEARTBEAT_STALE
    counters = runtime.counters()
    assert counters.heartbeats_ignored == 5 and counters.heartbeats == 0
    assert sum("rogue-1" in r.getMessage() for r in caplog.records) == 1  # logged once, not per beat


def test_a_controller_token_whose_server_is_gone_no_longer_validates_its_heartbeats(rig):
    runtime, *_ = rig
    beat = Heartbeat(sender="srv", seq=1, sent_at=1000.0, protocol_version=PROTOCOL_VERSION)
    assert runtime.handle_heartbeat(beat)
    runtime.controller_lost(SRV_TOKEN)
    assert not runtime.handle_heartbeat(beat)


def test_malformed_payloads_are_logged_once_per_reason_then_summarised(rig, caplog):
    runtime, _, clock, _, _ = rig
    for _ in range(100):
        runtime.note_malformed("cmd", "server message: seq: Input should be a valid integer", "seq: int_type")
        runtime.note_malformed("heartbeat", "server message: <root>: Invalid JSON", "<root>: json_invalid")
    lines = [r.getMessage() for r in caplog.records]
    assert len(lines) == 2, lines  # the first of each (where, reason), with its reason
    assert any("on cmd" in m and "seq: Input should be a valid integer" in m for m in lines)
    assert any("on heartbeat" in m and "Invalid JSON" in m for m in lines)
    clock.now += 5.1
    runtime.note_malformed("cmd", "server message: seq: Input should be a valid integer", "seq: int_type")
    assert "99 more like it" in caplog.records[-1].getMessage()
    assert runtime.counters().malformed == 201

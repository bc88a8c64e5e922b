"""Robot-side safety with a real server process: SIGKILL (liveliness gone) and SIGSTOP (heartbeats stop)."""

from __future__ import annotations

import os
import signal
import time

import pytest

from policy.vocabulary import Control, Primitive
from robot_bridge.protocol import EventKind, HoldReason
from tests.integration.bridge_rig import (
    STARTUP_TIMEOUT_S,
    start_bridge_and_observer,
    start_server_stub,
    wait_until,
)

pytestmark = pytest.mark.integration
HOLD_BUDGET_S = 0.5


@pytest.fixture
def moving_sim_robot(request):
    """A sim bridge whose APPROACH was started by a server stub subprocess; yields (observer, stub).

    Parametrised indirectly with extra bridge arguments.
    """
    extra = getattr(request, "param", ())
    bridge, observer = start_bridge_and_observer("fetch1", "sim", "--rate", "30", "--seed", "3", *extra)
    stub = start_server_stub(bridge)
    try:
        observer.states.wait_for(
            lambda s: (
                s.primitive is Primitive.APPROACH and not s.held and s.base_linear != 0 and s.controllers == 1
            ),
            STARTUP_TIMEOUT_S,
            "the robot driving toward the participant",
        )
        yield observer, stub
    finally:
        if stub.poll() is None:
            stub.kill()
        stub.wait()
        observer.close()
        bridge.stop()


def _held_event(observer, reason: HoldReason, after: float):
    return observer.events.wait_for(
        lambda e: e.kind is EventKind.HELD and e.hold_reason is reason and e.stamp >= after,
        3.0,
        f"a HELD ({reason.value}) event",
    )


# The stub's heartbeats keep coming until the kill; the longest allowed watchdog timeout keeps a
# heartbeat delayed by a loaded machine from holding the robot before the test pulls the plug.
@pytest.mark.parametrize("moving_sim_robot", [("--heartbeat-timeout", "0.48")], indirect=True)
def test_killing_the_server_process_holds_the_robot_within_half_a_second(moving_sim_robot):
    observer, stub = moving_sim_robot
    killed_at = time.time()
    os.kill(stub.pid, signal.SIGKILL)
    event = _held_event(observer, HoldReason.SERVER_LOST, after=killed_at)
    assert event.stamp - killed_at < HOLD_BUDGET_S, f"held {event.stamp - killed_at:.3f} s after the kill"
    held = observer.states.wait_for(lambda s: s.held and s.stamp > event.stamp, 2.0, "a held state")
    assert held.hold_reason is HoldReason.SERVER_LOST and held.controllers == 0
    # it stays put: no motion without an explicit command
    time.sleep(0.6)
    later = observer.states.snapshot()[-1]
    assert later.held and (later.base_x, later.base_theta) == (held.base_x, held.base_theta)
    # a new controller resumes it explicitly
    observer.client.attach()
    wait_until(lambda: observer.states.snapshot()[-1].controllers == 1, 3.0, "the new controller seen")
    ack = observer.client.send_and_wait(Control.RESUME, timeout=2.0)
    assert ack is not None and ack.accepted
    observer.states.wait_for(
        lambda s: s.stamp > ack.received_at and not s.held and s.base_x != held.base_x,
        3.0,
        "the robot moving again",
    )


def test_a_hung_server_whose_heartbeats_stop_makes_the_robot_hold_within_half_a_second(moving_sim_robot):
    observer, stub = moving_sim_robot
    stopped_at = time.time()
    os.kill(stub.pid, signal.SIGSTOP)  # liveliness stays (link lease ~10 s); heartbeats stop
    try:
        event = _held_event(observer, HoldReason.HEARTBEAT_STALE, after=stopped_at)
    finally:
        os.kill(stub.pid, signal.SIGKILL)
    assert event.stamp - stopped_at < HOLD_BUDGET_S, f"held {event.stamp - stopped_at:.3f} s after the stop"


def test_heartbeats_from_the_callers_loop_keep_the_robot_moving_and_stopping_them_holds_it():
    """`attach(None)` + `beat()`: a server whose decision loop hangs stops beating, and the robot holds."""
    bridge, observer = start_bridge_and_observer("fetch1", "sim", "--seed", "4")
    try:
        client = observer.client
        client.attach(heartbeat_period_s=None)
        wait_until(
            lambda: (observer.states.snapshot() or [None])[-1] and observer.states.snapshot()[-1].controllers,
            3.0,
            "the controller token seen",
        )
        ack = client.send_and_wait(Primitive.APPROACH, timeout=2.0)
        assert ack is not None and ack.accepted
        until = time.monotonic() + 1.0
        beaten_at, longest_gap = time.monotonic(), 0.0
        while time.monotonic() < until:  # the "decision loop", beating every 0.05 s
            client.beat()  # (6x inside the robot's 0.3 s timeout: a loaded CI machine stalls a sleep for 0.1 s)
            now = time.monotonic()
            longest_gap, beaten_at = max(longest_gap, now - beaten_at), now
            time.sleep(0.05)
        last = observer.states.snapshot()[-1]
        assert not last.held, (
            f"held ({last.hold_reason}); the longest gap between beats was {longest_gap:.3f} s"
        )
        hung_at = time.time()  # the loop hangs: no more beats, the token stays
        event = _held_event(observer, HoldReason.HEARTBEAT_STALE, after=hung_at)
        assert event.stamp - hung_at < HOLD_BUDGET_S
    finally:
        observer.close()
        bridge.stop()

"""Console controls beyond approval: hold/resume by key, auto mode's countdown and veto, lease take-over."""

from __future__ import annotations

import pytest

from tests.browser.lab import (
    moved_since,
    open_console,
    operator_url,
    query,
    reset_estop,
    start_server,
    wait_robot_state,
)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    # A long grace period and reject cooldown: on a slow machine the auto proposal must
    # not execute before the veto lands, nor be replaced before the page shows "vetoed".
    server = start_server(tmp_path_factory.mktemp("controls"), grace_period_s=10.0, reject_cooldown_s=10.0)
    yield server
    server.stop()


def test_hold_and_resume_keys_pause_the_running_primitive(pages, server, robot):
    page = open_console(pages, server, robot)
    page.wait_for_selector(
        "#proposal-card[data-status='pending'] #proposal-primitive:text('Approach')", timeout=20_000
    )
    page.keyboard.press("Enter")
    wait_robot_state(
        server,
        robot,
        lambda s: s["primitive"] == "APPROACH" and s["progress"] > 0.05,
        what="the approach under way",
    )
    page.keyboard.press("h")
    wait_robot_state(server, robot, lambda s: s["held"], what="the robot holding")
    page.wait_for_selector("#run-state:text('held')")
    assert moved_since(server, robot, 0.5) < 1e-3
    page.wait_for_selector("#resume:enabled")
    page.keyboard.press("r")
    wait_robot_state(
        server, robot, lambda s: not s["held"] and s["primitive"] == "APPROACH", what="the robot moving again"
    )
    actions = [
        r["action"]
        for r in query(
            server,
            "SELECT action FROM decisions WHERE session_id = ? ORDER BY id",
            (server.robot(robot)["session_id"],),
        )
    ]
    assert actions[-2:] == ["hold", "resume"]


def test_auto_mode_counts_down_and_escape_vetoes(pages, server, robot):
    page = open_console(pages, server, robot)
    page.click("#mode-switch [data-mode='auto']")
    page.wait_for_selector("#mode-switch [data-mode='auto'][aria-checked='true']")
    page.wait_for_selector("#arm:text('Arm auto')")  # auto proposes nothing until the operator arms it
    assert server.robot(robot)["armed"] is False and server.robot(robot)["proposal"] is None
    page.click("#arm")
    page.wait_for_selector("#arm:text('Armed')")
    page.wait_for_selector("#proposal-card.auto.pending", timeout=20_000)
    page.wait_for_selector("#proposal-countdown:text('executes in')")
    assert "Veto" in page.inner_text("#reject")
    with page.expect_response("**/veto", timeout=20_000) as vetoed:  # the key really sent the veto
        page.keyboard.press("Escape")
    assert vetoed.value.ok, f"veto refused: {vetoed.value.status} {vetoed.value.text()}"
    page.wait_for_selector("#proposal-card[data-status='vetoed']")
    assert server.robot(robot)["state"]["primitive"] is None  # vetoed before it ran
    assert server.robot(robot)["mode"] == "auto"
    # A reconnect's snapshot no longer carries the proposal (the server cleared it): the card keeps its outcome.
    vetoed_id = page.get_attribute("#proposal-card", "data-proposal-id")
    page.evaluate("window.__console.socket.drop()")
    page.wait_for_function("() => window.__console.state.snapshots >= 2 && window.__console.socket.connected")
    card = page.locator("#proposal-card")
    assert card.get_attribute("data-proposal-id") == vetoed_id
    assert card.get_attribute("data-status") == "vetoed"


def test_take_over_moves_the_lease_between_consoles(pages, server, robot):
    first = open_console(pages, server, robot)
    second = pages.open(operator_url(server, robot))
    second.wait_for_selector("#lease-text:text('Watching')")
    assert second.is_disabled("#approve") and second.is_disabled("#mode-switch [data-mode='auto']")
    second.click("#lease-take")
    second.wait_for_selector("#lease-text:text('You have control')")
    first.wait_for_selector("#lease-text:text('Watching')")
    assert first.is_disabled("#mode-switch [data-mode='auto']")
    # Any operator console can e-stop, lease or not.
    first.click("#estop")
    first.wait_for_selector("#estop-text:text('robot confirmed')", timeout=10_000)
    second.wait_for_selector("#estop-banner:visible")
    reset_estop(second)
    kinds = [
        r["kind"] for r in query(server, "SELECT kind FROM events WHERE robot_id = ? ORDER BY id", (robot,))
    ]
    assert "lease" in kinds and "estop" in kinds


def test_an_estop_that_cannot_reach_the_server_says_so_and_can_be_pressed_again(pages, server, robot):
    page = open_console(pages, server, robot)
    page.route("**/estop", lambda route: route.abort("connectionrefused"))  # the network fails
    page.click("#estop")
    page.wait_for_selector("#estop-text:text('DID NOT REACH THE SERVER')")
    assert "robot's own emergency stop" in page.inner_text("#estop-text")
    assert not server.robot(robot)["estop"]["latched"]
    page.unroute("**/estop")
    page.click("#estop")
    page.wait_for_selector("#estop-text:text('robot confirmed')", timeout=10_000)
    reset_estop(page)


def test_teleop_manual_primitive_by_key_runs_with_the_chosen_otp(pages, server, robot):
    page = open_console(pages, server, robot)
    page.click("#mode-switch [data-mode='teleop']")
    page.wait_for_selector("#proposal-primitive:text('Teleop: manual buttons')")
    page.keyboard.press("3")
    assert page.get_attribute("#manual-otp [data-otp='RIGHT']", "aria-checked") == "true"
    page.keyboard.press("a")  # manual approach
    state = wait_robot_state(
        server, robot, lambda s: s["primitive"] == "APPROACH", what="the manual approach"
    )
    assert state["otp"] == "RIGHT"
    decision = query(
        server,
        "SELECT action, executed_primitive, executed_otp FROM decisions WHERE session_id = ? ORDER BY id DESC LIMIT 1",
        (server.robot(robot)["session_id"],),
    )[0]
    assert tuple(decision) == ("manual", "APPROACH", "RIGHT")


def test_the_header_says_when_recording_is_behind(pages, server, robot):
    """A second connection holds the study record's write lock: the e-stop still works and the header says
    "recording behind by N s" until the writer has caught up."""
    import sqlite3

    page = open_console(pages, server, robot)
    lock = sqlite3.connect(server.db, timeout=10, isolation_level=None)
    lock.execute("BEGIN IMMEDIATE")
    try:
        page.click("#estop")
        page.wait_for_selector("#estop-text:text('robot confirmed')", timeout=10_000)
        page.wait_for_selector("#h-recording:text('recording behind by')", timeout=10_000)
    finally:
        lock.execute("ROLLBACK")
        lock.close()
    page.wait_for_selector("#h-recording", state="hidden", timeout=10_000)
    reset_estop(page)

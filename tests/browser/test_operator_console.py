"""The operator console in Chromium against a real server and a sim robot per test.

An operator approves with the keyboard (changing the OTP), the sim robot does
it, the e-stop button stops it with the robot's acknowledgement on screen, and
a page that loses its socket or is reloaded recovers its state and its lease.
"""

from __future__ import annotations

import pytest

from tests.browser.lab import (
    moved_since,
    open_console,
    query,
    reset_estop,
    start_server,
    wait_robot_state,
    wait_rows,
)

OTP_RIGHT_Y = -0.35


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = start_server(tmp_path_factory.mktemp("console"))
    yield server
    server.stop()


def wait_pending(page, primitive: str) -> str:
    page.wait_for_selector(
        f"#proposal-card[data-status='pending'] #proposal-primitive:text('{primitive}')", timeout=20_000
    )
    return page.get_attribute("#proposal-card", "data-proposal-id")


def test_keyboard_approval_with_a_changed_otp_drives_the_sim_robot(pages, server, robot):
    page = open_console(pages, server, robot)
    first = wait_pending(page, "Approach")
    assert "Enter" in page.inner_text("#approve") and "Esc" in page.inner_text("#reject")

    page.keyboard.press("3")  # RIGHT instead of the proposed MIDDLE
    assert page.get_attribute("#otp-choice [data-otp='RIGHT']", "aria-checked") == "true"
    assert "Approve as RIGHT" in page.inner_text("#approve")
    page.keyboard.press("Enter")

    state = wait_robot_state(
        server,
        robot,
        lambda s: s["primitive"] == "APPROACH" or s["status"] == "PARTICIPANT HANDOVER",
        what="the robot approaching the participant",
    )
    page.wait_for_selector("#run-primitive:text('Approach')")
    decision = wait_rows(server, "SELECT * FROM decisions WHERE proposal_id = ?", (first,))[0]
    assert (decision["action"], decision["proposed_otp"], decision["executed_otp"]) == (
        "change_otp",
        "MIDDLE",
        "RIGHT",
    )
    assert decision["reaction_time_s"] is not None and decision["reaction_time_s"] > 0

    # At the participant the policy re-estimates the OTP for the reach: the card shows its own
    # proposal again (MIDDLE), and the operator changes it with the arrow key this time.
    second = wait_pending(page, "Reach")
    assert second != first
    assert page.get_attribute("#otp-choice [data-otp='MIDDLE']", "aria-checked") == "true"
    page.keyboard.press("ArrowRight")
    page.keyboard.press("Enter")
    state = wait_robot_state(server, robot, lambda s: s["arm_status"] == "REACHING", what="the arm reaching")
    assert state["otp"] == "RIGHT"
    assert state["handover_goal"][1] == pytest.approx(OTP_RIGHT_Y, abs=1e-6)
    commands = query(
        server,
        "SELECT name, otp FROM commands WHERE robot_id = ? AND kind = 'primitive' ORDER BY issued_at",
        (robot,),
    )
    assert [(c["name"], c["otp"]) for c in commands] == [("APPROACH", "RIGHT"), ("REACH", "RIGHT")]


def test_estop_click_stops_the_robot_and_shows_the_acknowledgement(pages, server, robot):
    page = open_console(pages, server, robot)
    wait_pending(page, "Approach")
    page.keyboard.press("Enter")
    wait_robot_state(
        server,
        robot,
        lambda s: s["primitive"] == "APPROACH" and s["progress"] > 0.05,
        what="the robot moving",
    )

    page.click("#estop")
    page.wait_for_selector("#estop-text:text('robot confirmed')", timeout=10_000)
    assert "E-STOPPED" in page.inner_text("#estop-banner")
    wait_robot_state(server, robot, lambda s: s["estopped"], what="the robot reporting its e-stop")
    assert moved_since(server, robot, 0.6) < 1e-3
    page.wait_for_selector("#run-state:text('e-stopped')")
    assert page.is_disabled("#approve") and page.is_disabled("#hold")

    # Reset takes two deliberate clicks; the first only asks.
    page.click("#estop-reset")
    assert server.robot(robot)["estop"]["latched"]
    page.click("#estop-reset-confirm")
    page.wait_for_selector("#estop-banner", state="hidden")
    assert not server.robot(robot)["estop"]["latched"]
    kinds = [
        r["kind"] for r in query(server, "SELECT kind FROM events WHERE robot_id = ? ORDER BY id", (robot,))
    ]
    assert "estop" in kinds


def test_estop_keyboard_shortcut_works_from_anywhere_on_the_page(pages, server, robot):
    page = open_console(pages, server, robot)
    page.click("#topbar .brand")  # focus on nothing in particular
    page.keyboard.press("Space")
    page.wait_for_selector("#estop-text:text('robot confirmed')", timeout=10_000)
    reset_estop(page)


def test_dropped_socket_and_reload_recover_state_and_lease(pages, server, robot):
    page = open_console(pages, server, robot)
    proposal = wait_pending(page, "Approach")
    snapshots = page.evaluate("window.__console.state.snapshots")

    page.evaluate("window.__console.socket.drop()")
    page.wait_for_function(
        "n => window.__console.state.snapshots > n && window.__console.wsStatus === 'open'", arg=snapshots
    )
    assert page.get_attribute("#proposal-card", "data-proposal-id") == proposal
    assert page.inner_text("#h-ws") == "live"

    page.reload()  # the token is gone from the URL; the tab's sessionStorage still has it
    assert "token=" not in page.url
    page.wait_for_selector("#lease-text:text('You have control')")
    assert wait_pending(page, "Approach") == proposal
    page.keyboard.press("Enter")
    wait_robot_state(
        server, robot, lambda s: s["primitive"] == "APPROACH", what="the approach after the reload"
    )

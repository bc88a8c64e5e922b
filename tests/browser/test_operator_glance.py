"""What the operator sees at a glance (issue 17): refusals with their reasons, a proposal card that tells what
was executed, one OTP everywhere, "NOT LIVE" when data stops, and one screen at 1366 x 768 that never shifts."""

from __future__ import annotations

import pytest

from tests.browser.lab import operator_url, query, reset_estop, start_server, wait_robot_state
from tests.integration.bridge_rig import wait_until

SMALL = {"width": 1366, "height": 768}
LARGE = {"width": 1920, "height": 1080}
NEEDED = [".view3d", ".proposal", "#refusal", ".running", ".classifiers", ".timeline"]  # during a handover


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = start_server(tmp_path_factory.mktemp("glance"), grace_period_s=2.0)
    yield server
    server.stop()


def console(pages, server, robot, viewport=SMALL):
    page = pages.open(operator_url(server, robot), viewport=viewport)
    page.wait_for_selector("#lease-text:text('You have control')")
    return page


def set_mode(page, mode: str) -> None:
    page.click(f"#mode-switch [data-mode='{mode}']")
    page.wait_for_selector(f"#mode-switch [data-mode='{mode}'][aria-checked='true']")


def box(page, selector: str) -> dict:
    return page.locator(selector).first.bounding_box()


def test_a_robot_refusal_stays_near_the_controls_with_its_reason(pages, server, robot, screenshot_dir):
    page = console(pages, server, robot)
    set_mode(page, "teleop")
    page.keyboard.press("t")  # Retract with nothing in the gripper: the sim robot refuses it
    page.wait_for_selector("#refusal:visible")
    page.wait_for_selector("#refusal-text:text('The robot refused Retract')", timeout=15_000)
    text = page.inner_text("#refusal-text")
    assert "NOT_POSSIBLE" in text and "needs the robot" in text, text  # the robot's reason and its own words
    page.wait_for_timeout(3000)  # longer than any toast: the refusal stays
    assert page.is_visible("#refusal") and "Retract" in page.inner_text("#refusal-text")
    page.screenshot(path=str(screenshot_dir / "console-refusal.png"))
    page.click("#refusal-dismiss")
    page.wait_for_selector("#refusal", state="hidden")

    set_mode(page, "auto")  # unarmed: no proposal, nothing moving
    page.keyboard.press("x")
    page.wait_for_selector("#refusal-text:text('Nothing to veto')")
    assert "refused" not in page.inner_text("#refusal-text")


def test_the_card_shows_the_otp_executed_after_approve_as_another(pages, server, robot):
    page = console(pages, server, robot)
    set_mode(page, "assist")
    page.wait_for_selector(
        "#proposal-card[data-status='pending'] #proposal-primitive:text('Approach')", timeout=30_000
    )
    proposed = page.inner_text("#proposal-otp")
    # The OTP row, the estimate line and the card agree while the proposal is open.
    assert page.inner_text("[data-classifier='otp'] .bar-value") == proposed
    assert page.inner_text("#otp-estimate").startswith(proposed)
    other = "LEFT" if proposed != "LEFT" else "RIGHT"
    page.keyboard.press("1" if other == "LEFT" else "3")
    page.wait_for_selector(f"#approve:text('Approve as {other}')")
    page.keyboard.press("Enter")
    page.wait_for_selector(f"#proposal-card[data-outcome='approved as {other}']")
    assert page.inner_text("#proposal-otp") == other
    assert page.inner_text("#proposal-status").lower() == f"approved as {other}".lower()
    rows = query(
        server,
        "SELECT executed_otp FROM decisions WHERE proposal_id = ?",
        (page.get_attribute("#proposal-card", "data-proposal-id"),),
    )
    assert [r["executed_otp"] for r in rows] == [other]


def test_an_auto_executed_proposal_reads_auto_executed(pages, server, robot):
    page = console(pages, server, robot)
    set_mode(page, "auto")
    page.click("#arm")
    page.wait_for_selector("#proposal-card.auto.pending", timeout=30_000)
    page.wait_for_selector("#proposal-card[data-outcome='auto-executed']", timeout=20_000)
    assert page.inner_text("#proposal-status").lower() == "auto-executed"
    assert page.inner_text("#proposal-otp") not in ("", "–")


def test_stale_data_says_not_live_and_disables_approve_and_manual(pages, server, robot, screenshot_dir):
    page = console(pages, server, robot)
    set_mode(page, "teleop")
    page.wait_for_selector("#stale", state="hidden")
    assert page.is_enabled(".manual [data-primitive='APPROACH']")
    page.context.set_offline(True)
    page.wait_for_selector("#stale:visible", timeout=5_000)
    assert "NOT LIVE" in page.inner_text("#stale")
    assert page.is_disabled(".manual [data-primitive='APPROACH']") and page.is_disabled("#approve")
    assert page.is_enabled("#estop")  # never the e-stop
    assert page.inner_text("#h-robot") != "robot alive" and page.inner_text("#h-ws") != "live"
    page.keyboard.press("a")  # the key is refused as plainly as the button is off
    page.wait_for_selector("#refusal-text:text('not sent: the page is not live')")
    page.screenshot(path=str(screenshot_dir / "console-stale.png"))
    page.context.set_offline(False)
    page.wait_for_selector("#stale", state="hidden", timeout=5_000)
    page.wait_for_selector(".manual [data-primitive='APPROACH']:enabled")
    assert page.inner_text("#h-ws") == "live"


def test_one_screen_at_1366_and_no_shift(pages, server, robot, screenshot_dir):
    one_screen_and_no_shift(pages, server, robot, SMALL, screenshot_dir)


def test_one_screen_at_1920_and_no_shift(pages, server, robot, screenshot_dir):
    one_screen_and_no_shift(pages, server, robot, LARGE, screenshot_dir)


def one_screen_and_no_shift(pages, server, robot, viewport, screenshot_dir):
    page = console(pages, server, robot, viewport)
    needed = NEEDED + ([".session", ".model"] if viewport is LARGE else [])
    for selector in needed:
        b = box(page, selector)
        assert b["y"] + b["height"] <= viewport["height"] + 0.5, f"{selector} below the fold: {b}"
    before = {s: box(page, s) for s in (".view3d", ".proposal", ".running", ".classifiers", ".timeline")}
    page.click("#estop")
    page.wait_for_selector("#estop-banner:visible")
    wait_robot_state(server, robot, lambda s: s["estopped"], what="the e-stop")
    assert {s: box(page, s) for s in before} == before, "the e-stop banner moved the page"
    if viewport is SMALL:
        page.screenshot(path=str(screenshot_dir / "console-estop-1366.png"))
    reset_estop(page)
    other = pages.open(operator_url(server, robot), viewport=viewport)
    other.wait_for_selector("#lease-text:text('Watching')")
    other.click("#lease-take")
    page.wait_for_selector("#lease-text:text('Watching')")
    page.wait_for_selector("#refusal-text:text('took control')")  # said where the operator looks
    assert {s: box(page, s) for s in before} == before, "the Watching pill moved the page"
    name = "console-1366.png" if viewport is SMALL else "console-1920.png"
    page.screenshot(path=str(screenshot_dir / name))


def test_timeline_labels_fit_their_segments(pages, server, robot):
    page = console(pages, server, robot)
    set_mode(page, "assist")
    page.wait_for_selector("#proposal-card[data-status='pending']", timeout=30_000)
    page.keyboard.press("Enter")
    wait_robot_state(server, robot, lambda s: s["primitive"] == "APPROACH", what="the approach")

    def labelled():
        return page.evaluate("""() => [...document.querySelectorAll('#timeline-bar .seg')]
            .map((s) => ({text: s.textContent, fits: s.scrollWidth <= s.clientWidth}))""")

    segs = wait_until(lambda: (s := labelled()) and len(s) >= 2 and s, 20, "two timeline segments", poll=0.2)
    assert all(s["fits"] for s in segs if s["text"]), segs


@pytest.mark.slow
def test_end_session_stays_armed_for_ten_seconds(pages, server, robot):
    page = console(pages, server, robot)
    page.fill("#participant-code", "P17")
    page.click("#session-form button[type='submit']")
    page.wait_for_selector("#session-end:enabled")
    page.click("#session-end")
    page.wait_for_selector("#session-end:text('Click again to end')")
    page.wait_for_timeout(7000)  # what is tested: a second click 7 s later still ends the session
    assert "Click again" in page.inner_text("#session-end")
    sid = server.robot(robot)["session_id"]
    page.click("#session-end")
    wait_until(
        lambda: query(server, "SELECT ended_at FROM sessions WHERE id = ?", (sid,))[0]["ended_at"],
        10,
        "the session ended",
    )

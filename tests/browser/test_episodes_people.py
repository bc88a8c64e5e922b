"""Episodes and people as they happened, in the real pages: hold and resume keep one episode, the timeline and the
episode list agree (number and session time), names given at login are recorded and shown."""

from __future__ import annotations

import re

import pytest

from tests.browser.lab import (
    log_in,
    observer_url,
    operator_url,
    query,
    start_server,
    wait_robot_state,
    wait_rows,
)


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = start_server(tmp_path_factory.mktemp("episodes"))
    yield server
    server.stop()


def seconds(clock_text: str) -> int:
    """'m:ss' or 'h:mm:ss' -> seconds."""
    parts = [int(p) for p in re.search(r"(\d+(?::\d\d)+)", clock_text).group(1).split(":")]
    return sum(p * 60**i for i, p in enumerate(reversed(parts)))


def hold_and_resume(page, server, robot) -> None:
    wait_robot_state(
        server, robot, lambda s: s["primitive"] == "APPROACH" and not s["held"], what="approaching"
    )
    page.keyboard.press("h")
    wait_robot_state(server, robot, lambda s: s["held"], what="the approach held")
    page.wait_for_selector("#resume:enabled")
    page.keyboard.press("r")
    wait_robot_state(server, robot, lambda s: not s["held"] and s["primitive"] == "APPROACH", what="resumed")


def timeline_agrees_with_the_list(page, number: int) -> None:
    page.wait_for_selector(f"#timeline-episode:text-is('{number}')")
    running = page.wait_for_selector("#episode-rows tr.running")
    assert running.get_attribute("data-episode") == str(number)
    assert len(page.query_selector_all(f"#episode-rows tr[data-episode='{number}']")) == 1
    # Both clocks are session time on the server's clock (the timeline's is the newest state's).
    timeline = seconds(page.inner_text("#timeline-phase"))
    session = seconds(page.inner_text("#session-clock"))
    assert 0 <= session - timeline <= 2, (
        page.inner_text("#timeline-phase"),
        page.inner_text("#session-clock"),
    )


@pytest.mark.slow
def test_hold_resume_keep_one_episode_and_the_timeline_matches_the_list(pages, server, robot):
    console = pages.open(operator_url(server, robot))
    log_in(console, "Ada Lovelace")
    console.wait_for_selector("#lease-text:text('You have control')")
    console.fill("#participant-code", "P11")
    console.select_option("#condition", "assist")
    console.click("#session-form button[type='submit']")
    console.wait_for_selector("#session-title:has-text('P11')")
    session_id = server.robot(robot)["session_id"]
    console.click("#mode-switch [data-mode='teleop']")
    console.wait_for_selector("#mode-switch [data-mode='teleop'][aria-checked='true']")

    console.keyboard.press("a")  # manual approach, held and resumed twice on the way
    hold_and_resume(console, server, robot)
    hold_and_resume(console, server, robot)
    wait_robot_state(
        server,
        robot,
        lambda s: s["primitive"] is None and s["status"] == "TO PARTICIPANT",
        what="the robot at the participant",
    )
    timeline_agrees_with_the_list(console, 0)
    episodes = query(server, "SELECT number, mode FROM episodes WHERE session_id = ?", (session_id,))
    assert [tuple(e) for e in episodes] == [(0, "teleop")]
    assert query(server, "SELECT condition FROM sessions WHERE id = ?", (session_id,))[0][0] == "assist"

    observer = pages.open(observer_url(server))
    log_in(observer, "Grace Hopper")
    card = observer.wait_for_selector("#current-episode .episode-card[data-episode='0']")
    card.wait_for_selector("button[data-type='ROBOT TO HUMAN']:enabled")
    card.query_selector("button[data-type='ROBOT TO HUMAN']").click()
    card.wait_for_selector(".save-state:text('revision 1')")
    row = console.wait_for_selector("#episode-rows tr[data-episode='0']:has-text('Grace Hopper')")
    assert "ROBOT TO HUMAN" in row.inner_text() and "teleop" in row.inner_text()
    card.query_selector("button:text('History')").click()
    card.wait_for_selector(".history div:has-text('Grace Hopper')")

    # A second tab of another operator sees the lease holder and the e-stop by name, not by tab id.
    other = pages.open(operator_url(server, robot))
    log_in(other, "Alan Turing")
    other.wait_for_selector("#lease-text:text('Watching · control: Ada Lovelace')")
    other.keyboard.press("s")
    console.wait_for_selector("#estop-text:has-text('by Alan Turing')")
    # The e-stop goes out before its record is fsynced, and the journal reaches SQLite after that: wait for it.
    wait_rows(server, "SELECT id FROM decisions WHERE session_id = ? AND action = 'estop'", (session_id,))

    people = {
        r["action"]: (r["person"], r["mode"])
        for r in query(
            server, "SELECT action, person, mode FROM decisions WHERE session_id = ?", (session_id,)
        )
    }
    assert people["hold"] == people["resume"] == people["manual"] == ("Ada Lovelace", "teleop")
    assert people["estop"] == ("Alan Turing", "teleop")
    label = wait_rows(server, "SELECT person, author FROM annotations WHERE session_id = ?", (session_id,))[0]
    assert label["person"] == "Grace Hopper" and label["author"].startswith("tab-")
    assert query(server, "SELECT handover_type FROM episodes WHERE session_id = ?", (session_id,))[0][0] == (
        "ROBOT TO HUMAN"
    )

"""The observer labels an episode in Chromium; the operator console shows it live; the store keeps every revision."""

from __future__ import annotations

import json

import pytest

from tests.browser.lab import (
    log_in,
    observer_url,
    operator_url,
    query,
    start_robot,
    start_server,
    wait_robot_state,
    wait_rows,
)

ROBOT = "b-observed"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = start_server(tmp_path_factory.mktemp("observer"))
    bridge = start_robot(server, ROBOT)
    yield server
    bridge.stop()
    server.stop()


def test_session_setup_labels_and_their_history(pages, server, screenshot_dir):
    console = pages.open(operator_url(server, ROBOT))
    log_in(console, "Ada Lovelace")
    console.wait_for_selector("#lease-text:text('You have control')")
    # Session setup on the console: participant code, condition, then a stage.
    console.fill("#participant-code", "P07")
    console.select_option("#condition", "assist")
    console.click("#session-form button[type=submit]")
    console.wait_for_selector("#hdr-participant:text('P07')")
    console.click("#stage-next")  # Preparation
    console.wait_for_selector("#hdr-stage:text('Preparation')")
    console.click("#stage-buttons [data-stage='Questionnaire']")
    console.wait_for_selector("#hdr-stage:text('Questionnaire')")
    console.wait_for_selector("#stage-next:text('Next: Assembly')")
    console.click("#stage-next")
    console.wait_for_selector("#hdr-stage:text('Assembly')")
    stages = [
        r["name"]
        for r in query(
            server,
            "SELECT name FROM stages WHERE session_id = ? ORDER BY id",
            (server.robot(ROBOT)["session_id"],),
        )
    ]
    assert stages == ["Preparation", "Questionnaire", "Assembly"]
    session_id = server.robot(ROBOT)["session_id"]

    # An episode starts when the approved approach sets off.
    console.wait_for_selector(
        "#proposal-card[data-status='pending'] #proposal-primitive:text('Approach')", timeout=20_000
    )
    console.keyboard.press("Enter")
    wait_robot_state(
        server, ROBOT, lambda s: s["base_status"] == "TO PARTICIPANT", what="episode 0 under way"
    )

    observer = pages.open(observer_url(server), viewport={"width": 1300, "height": 900})
    log_in(observer, "Grace Hopper")
    card = observer.wait_for_selector("#current-episode .episode-card[data-episode='0']", timeout=20_000)
    assert observer.inner_text("#obs-participant") == "P07"
    card.wait_for_selector("button[data-quality='GOOD']:enabled")
    card.query_selector("button[data-quality='GOOD']").click()
    card.wait_for_selector(".save-state:text('revision 1')")
    card.query_selector("button[data-type='ROBOT TO HUMAN']").click()
    card.wait_for_selector(".save-state:text('revision 2')")
    card.query_selector("button[data-error='timing_late']").click()
    card.wait_for_selector(".save-state:text('revision 3')")
    card.query_selector("textarea").type("reached before she looked up")
    card.query_selector("textarea").press("Control+Enter")
    card.wait_for_selector(".save-state:text('revision 4')")
    assert card.query_selector("button[data-quality='GOOD']").get_attribute("aria-checked") == "true"

    # The console shows the labels as they arrive, without a reload.
    row = console.wait_for_selector(
        "#episode-rows tr[data-episode='0'] td.observer:has-text('reached before she looked up')"
    )
    text = row.inner_text()
    assert "GOOD" in text and "Robot → human" in text and "Timing late" in text

    # Stored at once, one revision per click, the newest carrying every field.
    rows = wait_rows(
        server,
        "SELECT * FROM annotations WHERE session_id = ? AND episode = 0 ORDER BY revision",
        (session_id,),
        count=4,
    )
    latest = rows[-1]
    assert [r["revision"] for r in rows] == [1, 2, 3, 4]
    assert (latest["quality"], latest["handover_type"], json.loads(latest["errors"])) == (
        "GOOD",
        "ROBOT TO HUMAN",
        ["timing_late"],
    )
    assert latest["notes"] == "reached before she looked up" and latest["notes_time_s"] is not None
    assert latest["author"] and latest["person"] == "Grace Hopper"  # tab id and the name given at login

    # Editable afterwards: a change is a new revision, the old ones stay, the console follows.
    card.query_selector("button[data-quality='BAD']").click()
    card.wait_for_selector(".save-state:text('revision 5')")
    card.query_selector("button:text('History')").click()
    card.wait_for_selector(".history div:text-matches('rev 1 .*Good')")
    assert len(card.query_selector_all(".history div")) == 5
    console.wait_for_selector("#episode-rows tr[data-episode='0'] .badge.BAD")
    assert (
        len(query(server, "SELECT id FROM annotations WHERE session_id = ? AND episode = 0", (session_id,)))
        == 5
    )

    observer.screenshot(path=str(screenshot_dir / "observer.png"))


def test_viewer_token_sees_the_labels_but_cannot_change_them(pages, server):
    from tests.integration.server_rig import TOKENS

    viewer = pages.open(f"{server.base}/observer.html?token={TOKENS['viewer']}")
    viewer.wait_for_selector("#obs-role:text('viewer')")
    card = viewer.wait_for_selector("#current-episode .episode-card", timeout=20_000)
    assert card.query_selector("button[data-quality='GOOD']").is_disabled()

"""A short simulated session (sim bridge, real server) driven over REST; in Chromium: the questionnaire tablet
opened by the operator holds the robot and stores the participant's answers; after "End session" the observer
picks the ended session, sees which episodes lack labels and labels them; the report page shows the numbers
the report library computes from the same record, with its figures."""

from __future__ import annotations

import pytest

from server.report.record import load_record
from server.report.tables import otp_fifths_table, study_table, workload_table
from server.store import open_existing_store
from tests.browser.lab import TOKENS, observer_url, query, start_robot, start_server, wait_robot_state
from tests.integration.bridge_rig import wait_until
from tests.integration.tablet import participant_token

pytestmark = pytest.mark.slow  # a simulated session: about two minutes in all

ROBOT = "b-report"
SIZES = {"1366x768": {"width": 1366, "height": 768}, "1920x1080": {"width": 1920, "height": 1080}}
SHOT_SIZES = {"1366x768": "", "1920x1080": "-1920"}


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = start_server(tmp_path_factory.mktemp("report"))
    bridge = start_robot(server, ROBOT)
    yield server
    bridge.stop()
    server.stop()


def _ok(response):
    assert response.status_code in (200, 201), response.text
    return response.json()


def _until(server, predicate, timeout: float, what: str) -> dict:
    """Wait for a robot state; on a loaded machine the robot may hold itself (stale heartbeat): resume it."""

    def check(state):
        if state["held"] and state.get("hold_reason") in ("HEARTBEAT_STALE", "SERVER_LOST"):
            server.post(f"/api/robots/{ROBOT}/control", {"control": "RESUME"})
        return predicate(state)

    return wait_robot_state(server, ROBOT, check, timeout, what)


def _run(server, primitive: str, otp: str | None = None, until=lambda s: True, what: str = "") -> None:
    _ok(server.post(f"/api/robots/{ROBOT}/primitive", {"primitive": primitive, "otp": otp}))
    _until(server, lambda s: s["primitive"] == primitive, 20, f"{primitive} running")
    _until(server, lambda s: s["primitive"] is None and until(s), 60, what or f"{primitive} done")


def _approve(server, primitive: str, otp: str | None, until=lambda s: True) -> None:
    """Approve the policy's proposal of `primitive` (assist mode), changing its OTP to `otp` if given."""

    def pending():
        p = server.robot(ROBOT).get("proposal")
        return p if p and p["status"] == "pending" and p["primitive"] == primitive else None

    proposal = wait_until(pending, 30, f"a {primitive} proposal")
    _ok(server.post(f"/api/proposals/{proposal['id']}/approve", {"otp": otp} if otp else {}))
    _until(server, lambda s: s["primitive"] == primitive, 20, f"{primitive} running")
    _until(server, lambda s: s["primitive"] is None and until(s), 60, f"{primitive} done")


def _back_at_storage(server) -> None:
    """RETRACT, then the storage exchange (the sim's experimenter usually starts it; if not, the operator does)."""
    _run(server, "RETRACT", None)
    ready = lambda s: s["primitive"] is None and s["status"] == "ROTATE TO PARTICIPANT"  # noqa: E731
    try:
        _until(server, lambda s: ready(s) or s["primitive"] == "STORAGE_EXCHANGE", 8, "the storage exchange")
    except AssertionError:
        server.post(f"/api/robots/{ROBOT}/primitive", {"primitive": "STORAGE_EXCHANGE"})
    _until(server, ready, 60, "back at the storage desk, ready for the next episode")


def _cycle(server, otp: str) -> None:
    _run(server, "APPROACH", otp, lambda s: s["status"] == "TO PARTICIPANT")
    _run(server, "REACH", otp)
    _back_at_storage(server)


@pytest.fixture(scope="module")
def session(server):
    """Session P-R1: two full handover cycles in teleop mode, then the questionnaire test adds the rest."""
    sid = _ok(
        server.post("/api/sessions", {"participant_code": "P-R1", "condition": "assist", "robot_id": ROBOT})
    )["id"]
    _ok(server.post(f"/api/robots/{ROBOT}/lease", {"take_over": True}))
    _ok(server.put(f"/api/robots/{ROBOT}/mode", {"mode": "teleop"}))
    _ok(server.post(f"/api/sessions/{sid}/stage", {"name": "Assembly"}))
    _cycle(server, "LEFT")
    # assist mode: the policy proposes (the constant policy: MIDDLE), the operator approves and corrects
    _ok(server.put(f"/api/robots/{ROBOT}/mode", {"mode": "assist"}))
    _approve(server, "APPROACH", None, lambda s: s["status"] == "TO PARTICIPANT")
    _approve(server, "REACH", "RIGHT")
    _ok(server.put(f"/api/robots/{ROBOT}/mode", {"mode": "teleop"}))
    _back_at_storage(server)
    return sid


def _answer_screen(tablet) -> None:
    for item in tablet.query_selector_all(".q-item"):
        buttons = item.query_selector_all(".q-points button")
        buttons[len(buttons) // 2].click()
    tablet.click("#q-next:not([disabled])")


def test_questionnaire_tablet_holds_the_robot_and_stores_answers(pages, server, session, screenshot_dir):
    _ok(server.post(f"/api/robots/{ROBOT}/primitive", {"primitive": "APPROACH", "otp": "MIDDLE"}))
    _until(server, lambda s: s["primitive"] == "APPROACH" and not s["held"], 20, "approaching")
    # The experimenter opens it from the same page with the operator's token.
    operator = pages.open(f"{server.base}/questionnaire.html?token={TOKENS['operator']}", SIZES["1366x768"])
    operator.wait_for_selector(f"#q-session option[value='{session}']", state="attached")
    operator.click("#q-open")
    operator.wait_for_selector("#q-operator-status:has-text('robot b-report held')")
    wait_robot_state(
        server, ROBOT, lambda s: s["held"] and s["hold_reason"] == "OPERATOR", 5, "the robot held"
    )

    tablet = pages.open(
        f"{server.base}/questionnaire.html?token={participant_token(server)}", SIZES["1366x768"]
    )
    tablet.wait_for_selector(".q-card[data-scale='fluency']")
    assert tablet.is_hidden("#operator-bar")  # the tablet has no experimenter controls
    # Large touch targets: every answer button at least 60 px tall and 100 px wide at 1366 x 768.
    sizes = tablet.eval_on_selector_all(
        ".q-points button", "bs => bs.map(b => [b.offsetWidth, b.offsetHeight])"
    )
    assert sizes and all(w >= 100 and h >= 60 for w, h in sizes), sizes
    assert tablet.is_disabled("#q-next")  # nothing skipped: every item needs an answer
    tablet.screenshot(path=str(screenshot_dir / "questionnaire.png"))
    big = pages.open(
        f"{server.base}/questionnaire.html?token={participant_token(server)}", SIZES["1920x1080"]
    )
    big.wait_for_selector(".q-card[data-scale='fluency']")
    big.screenshot(path=str(screenshot_dir / "questionnaire-1920.png"))
    screens = 0
    while tablet.query_selector("#q-done") is None:
        tablet.wait_for_selector(".q-card[data-scale], #q-done")
        if tablet.query_selector("#q-done"):
            break
        if tablet.get_attribute(".q-card", "data-scale") == "anthropomorphism":
            tablet.screenshot(path=str(screenshot_dir / "questionnaire-differential.png"))
        before = tablet.get_attribute(".q-card", "data-scale")
        _answer_screen(tablet)
        tablet.wait_for_function("b => !document.querySelector(`.q-card[data-scale='${b}']`)", arg=before)
        screens += 1
        assert server.robot(ROBOT)["state"]["held"], "the robot moved while the questionnaire was open"
    assert screens == 7  # collaboration (3 scales) + perception (4), one per screen
    rows = query(
        server,
        "SELECT stage, instrument, count(*) n FROM questionnaire_answers WHERE session_id = ?"
        " GROUP BY stage, instrument ORDER BY instrument",
        (session,),
    )
    assert [(r["stage"], r["instrument"], r["n"]) for r in rows] == [
        ("Assembly", "collaboration", 10),
        ("Assembly", "perception", 12),
    ]
    operator.click("#q-close")
    operator.wait_for_selector("#q-operator-status:text('no questionnaire open')")
    tablet.wait_for_selector("#q-waiting")
    assert server.robot(ROBOT)["state"]["held"]  # closing does not move it: the operator resumes
    _ok(server.post(f"/api/robots/{ROBOT}/control", {"control": "RESUME"}))
    _until(server, lambda s: s["primitive"] is None and s["status"] == "TO PARTICIPANT", 60, "arrived")
    _run(server, "REACH", "MIDDLE")
    _back_at_storage(server)
    _ok(server.post(f"/api/sessions/{session}/end"))


@pytest.mark.parametrize("size", SIZES)
def test_observer_labels_an_ended_session(pages, server, session, size, screenshot_dir):
    assert server.get(f"/api/sessions/{session}").json()["ended_at"] is not None
    episodes = [
        r["number"]
        for r in query(server, "SELECT number FROM episodes WHERE session_id = ? ORDER BY number", (session,))
    ]
    assert len(episodes) >= 3
    labelled = {
        r["episode"]
        for r in query(
            server,
            "SELECT DISTINCT episode FROM annotations WHERE session_id = ? AND quality IS NOT NULL",
            (session,),
        )
    }
    page = pages.open(observer_url(server), SIZES[size])
    page.wait_for_selector(f"#session-select option[value='{session}']:has-text('ended')", state="attached")
    page.select_option("#session-select", str(session))
    missing = [n for n in episodes if n not in labelled]
    page.wait_for_selector(
        f"#unlabelled-count:has-text('{len(missing)} of {len(episodes)} episodes without a label')"
    )
    page.check("#only-unlabelled")
    page.wait_for_function(
        "n => document.querySelectorAll('#past-episodes .episode-card.unlabelled').length === n",
        arg=len(missing),
    )
    page.screenshot(path=str(screenshot_dir / f"observer-review{SHOT_SIZES[size]}.png"))
    page.click("#next-unlabelled")
    first = missing[0]
    card = f"#past-episodes .episode-card[data-episode='{first}']"
    page.click(f"{card} .group.quality button[data-quality='GOOD']")
    page.wait_for_selector(f"#unlabelled-count:has-text('{len(missing) - 1} of {len(episodes)}')")
    page.wait_for_selector(card, state="detached")  # only unlabelled ones are listed
    rows = query(
        server,
        "SELECT quality FROM annotations WHERE session_id = ? AND episode = ? ORDER BY revision DESC",
        (session, first),
    )
    assert rows[0]["quality"] == "GOOD"
    page.click("#obs-report")  # same tab: the observer's token comes along (sessionStorage)
    page.wait_for_selector("#r-status:has-text('session(s)')")
    assert page.query_selector("#table-study_by_session tbody tr") is not None


@pytest.mark.parametrize("size", SIZES)
def test_report_page_shows_the_reports_numbers(pages, server, session, size, screenshot_dir):
    page = pages.open(f"{server.base}/report.html?token={TOKENS['viewer']}", SIZES[size])
    page.wait_for_selector("#r-status:has-text('session(s)')")
    page.check(f"#r-sessions input[value='{session}']")
    page.wait_for_selector(f"#r-chosen:text('{session}')")
    page.wait_for_selector("#r-status:text('1 session(s)')")
    page.wait_for_function(
        "() => [...document.querySelectorAll('#r-plots img')].length === 3 && "
        "[...document.querySelectorAll('#r-plots img')].every(i => i.complete && i.naturalWidth > 300)"
    )
    store = open_existing_store(server.db)
    try:
        record = load_record(store, [str(session)])
    finally:
        store.close()
    expected = study_table(record, "session").rows[0]
    cells = (
        page.eval_on_selector_all("#table-study_by_session thead th", "hs => hs.map(h => h.textContent)"),
        page.eval_on_selector_all(
            "#table-study_by_session tbody tr:first-child td", "ds => ds.map(d => d.textContent)"
        ),
    )
    shown = dict(zip(*cells))
    assert shown["episodes"] == str(expected["episodes"]) and int(shown["episodes"]) >= 3
    assert float(shown["episode_length_s"]) == pytest.approx(expected["episode_length_s"], rel=1e-3)
    assert float(shown["otp_left_pct"]) == pytest.approx(expected["otp_left_pct"], rel=1e-3)
    work = workload_table(record, "session").rows[0]
    manual = page.eval_on_selector_all(
        "#table-workload_by_session tbody tr:first-child td", "ds => ds.map(d => d.textContent)"
    )
    heads = page.eval_on_selector_all(
        "#table-workload_by_session thead th", "hs => hs.map(h => h.textContent)"
    )
    assert dict(zip(heads, manual))["manual"] == str(work["manual"]) and work["manual"] >= 7
    fifths = otp_fifths_table(record).rows[0]
    assert fifths["decisions"] == 2  # the approved APPROACH kept MIDDLE, the REACH was changed to RIGHT
    shown = dict(
        zip(
            page.eval_on_selector_all("#table-otp_by_fifth thead th", "hs => hs.map(h => h.textContent)"),
            page.eval_on_selector_all(
                "#table-otp_by_fifth tbody tr:first-child td", "ds => ds.map(d => d.textContent)"
            ),
        )
    )
    assert shown["decisions"] == "2"
    page.screenshot(path=str(screenshot_dir / f"report{SHOT_SIZES[size]}.png"), full_page=False)

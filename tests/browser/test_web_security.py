"""The pages under the server's Content-Security-Policy in real Chromium: no violation while the console
(with its embedded 3D view), the observer page and /docs run; the 3D view connects with its scene key."""

from __future__ import annotations

import re

import pytest

from tests.browser.lab import observer_url, open_console, server_with_robot

ROBOT = "b-csp"
WATCH = """
window.__csp = [];
document.addEventListener("securitypolicyviolation", (e) => window.__csp.push(`${e.violatedDirective} ${e.blockedURI}`));
"""


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    with server_with_robot(tmp_path_factory.mktemp("csp"), ROBOT, scene_enabled=True, scene_port=0) as server:
        yield server


def watched(page):
    """Reload `page` with a listener for CSP violations installed before any of its scripts run."""
    page.add_init_script(WATCH)
    page.reload()
    return page


def test_console_with_its_3d_view_runs_without_csp_violations(pages, server):
    console = watched(open_console(pages, server, ROBOT))
    console.wait_for_selector("#classifier-bars .bar-row .fill[style*='width']")  # styles set by script
    console.wait_for_function(
        "() => new URL(document.querySelector('#scene').src).searchParams.has('websocket')"
    )
    src = console.evaluate("document.querySelector('#scene').src")
    socket = console.evaluate("new URL(document.querySelector('#scene').src).searchParams.get('websocket')")
    assert socket.startswith("ws://localhost:") and "key=" in socket, src
    # viser's client replaces its URL with the server it connected to once the socket is open.
    frame = console.frame_locator("#scene")
    frame.locator("canvas").first.wait_for(timeout=60_000)
    console.wait_for_timeout(500)
    assert console.evaluate("window.__csp") == []


def test_observer_page_runs_without_csp_violations(pages, server):
    observer = watched(pages.open(observer_url(server)))
    observer.wait_for_function("() => document.querySelector('#obs-ws').textContent !== 'connecting'")
    observer.wait_for_timeout(500)
    assert observer.evaluate("window.__csp") == []


def test_docs_page_renders_the_api_offline_under_the_csp(pages, server):
    docs = watched(pages.open(f"{server.base}/docs"))
    docs.wait_for_selector(".opblock", timeout=30_000)
    assert docs.locator(".opblock").count() >= 25
    assert docs.evaluate("window.__csp") == []


def test_the_printed_3d_view_url_opens_the_view_and_a_keyless_one_is_refused(pages, server):
    printed = next(m.group(1) for line in server.lines if (m := re.search(r"3D view:\s+(\S+)", line)))
    keyed, keyless = pages.open(printed), pages.open(printed.split("?")[0])
    # The panel's label comes from the server: only a connected client shows it.
    keyed.get_by_text("handover-console lab").first.wait_for(state="attached", timeout=60_000)
    keyless.wait_for_timeout(1000)
    assert keyless.get_by_text("handover-console lab").count() == 0

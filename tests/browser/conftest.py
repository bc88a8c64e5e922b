"""Real Chromium (Debian's /usr/bin/chromium via Playwright) against a real server and sim bridge.

Every test here is marked `browser`. A missing Chromium or Playwright fails
them (CI must run them, not pass by skipping); `make test-fast` leaves them out. Each test gets a fresh browser context (its own
sessionStorage, so its own client id). Screenshots go to the directory named
by HANDOVER_SCREENSHOTS (e.g. docs/img) or to pytest's temporary directory.
"""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import pytest

CHROMIUM = Path(os.environ.get("HANDOVER_CHROMIUM", "/usr/bin/chromium"))
# The flags DESIGN.md lists for headless Debian Chromium with software WebGL (Playwright adds --headless).
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]
VIEWPORT = {"width": 1600, "height": 1000}


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    here = Path(__file__).parent
    in_browser = [here in Path(item.fspath).parents for item in items]
    browser_items = [item for item, is_browser in zip(items, in_browser) if is_browser]
    for item in browser_items:
        item.add_marker(pytest.mark.browser)
    # Sync Playwright keeps an asyncio loop running on the main thread until the
    # session-scoped browser closes; any later test calling asyncio.run() would
    # fail, so the browser tests run last.
    items[:] = [item for item, is_browser in zip(items, in_browser) if not is_browser] + browser_items


def _missing() -> str | None:
    if not CHROMIUM.exists() and shutil.which(str(CHROMIUM)) is None:
        return f"Chromium not found at {CHROMIUM} (make browser-deps installs it)"
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright (Python) is not installed"
    return None


@pytest.fixture(scope="session")
def browser():
    missing = _missing()
    if missing:
        pytest.fail(f"browser tests cannot run: {missing}", pytrace=False)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        chromium = p.chromium.launch(
            executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, timeout=90_000
        )  # busy CI machines
        yield chromium
        chromium.close()


class Pages:
    """Opens pages in fresh contexts and remembers JavaScript errors so tests can assert there were none."""

    def __init__(self, browser):
        self.browser = browser
        self.contexts: list = []
        self.errors: list[str] = []

    def open(self, url: str, viewport: dict | None = None):
        context = self.browser.new_context(viewport=viewport or VIEWPORT)
        self.contexts.append(context)
        page = context.new_page()
        page.on("pageerror", lambda exc: self.errors.append(f"{url}: {exc}"))
        # Chromium reports what the server's Content-Security-Policy blocked as console errors: a page
        # that needs an inline script, a style attribute or an outside URL fails its test here.
        page.on("console", lambda m: self._csp_violation(url, m.text))
        page.set_default_timeout(30_000)  # generous: CI machines are shared and busy
        page.goto(url)
        return page

    def _csp_violation(self, url: str, text: str) -> None:
        if "Content Security Policy" in text:
            self.errors.append(f"{url}: {text}")

    def close(self) -> None:
        for context in self.contexts:
            context.close()


@pytest.fixture
def pages(browser) -> Iterator[Pages]:
    opened = Pages(browser)
    yield opened
    opened.close()
    assert not opened.errors, f"JavaScript errors: {opened.errors}"


@pytest.fixture(scope="session")
def screenshot_dir(tmp_path_factory) -> Path:
    target = os.environ.get("HANDOVER_SCREENSHOTS")
    path = Path(target) if target else tmp_path_factory.mktemp("screenshots")
    path.mkdir(parents=True, exist_ok=True)
    return path


@pytest.fixture
def robot(server, request) -> Iterator[str]:
    """A fresh sim robot per test (its own bridge process and id) on the module's `server`."""
    from tests.browser.lab import start_robot

    robot_id = "b-" + request.node.name.replace("test_", "")[:24].replace("_", "-")
    bridge = start_robot(server, robot_id)
    yield robot_id
    bridge.stop()

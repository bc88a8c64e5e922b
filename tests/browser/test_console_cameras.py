"""The camera panel beside the 3D view (issue 16): the sim robot's head and room frames show with a small
age; when the bridge stops, the frames are marked FROZEN (a loud overlay) within seconds. Real Chromium, a
real server and a real sim bridge process."""

from __future__ import annotations

import pytest

from tests.browser.lab import operator_url, start_robot, start_server
from tests.integration.bridge_rig import wait_until

pytestmark = pytest.mark.slow
SMALL = {"width": 1366, "height": 768}


def camera_ages(page) -> dict:
    return page.evaluate(
        """() => Object.fromEntries([...document.querySelectorAll('#cameras figure')].map(f => [f.dataset.camera,
             {age: parseFloat(f.querySelector('.camera-age').textContent), frozen: f.classList.contains('frozen'),
              overlay: !f.querySelector('.camera-frozen').hidden, width: f.querySelector('img').naturalWidth}]))"""
    )


def test_cameras_show_frames_and_look_frozen_when_the_bridge_stops(pages, tmp_path, screenshot_dir):
    server = start_server(tmp_path)
    bridge = start_robot(server, "cams")
    try:
        page = pages.open(operator_url(server, "cams"), viewport=SMALL)
        live = wait_until(
            lambda: (
                (c := camera_ages(page))
                and len(c) == 2
                and all(v["width"] > 0 and v["age"] < 1.0 for v in c.values())
                and c
            ),
            30.0,
            "both camera frames shown, younger than 1 s",
        )
        assert sorted(live) == ["head", "room"] and not any(
            v["frozen"] or v["overlay"] for v in live.values()
        )
        # beside the 3D view: inside its panel, under the view, on the one screen
        view, panel = page.locator(".view3d").bounding_box(), page.locator("#cameras").bounding_box()
        assert view["y"] <= panel["y"] and panel["y"] + panel["height"] <= view["y"] + view["height"] + 1
        assert panel["y"] + panel["height"] <= SMALL["height"]
        shown = page.evaluate("window.__console.camerasShown.filter(r => r.painted_at).length")
        assert shown >= 2
        page.screenshot(path=str(screenshot_dir / "console-cameras.png"))

        bridge.stop()
        frozen = wait_until(
            lambda: (c := camera_ages(page)) and all(v["frozen"] and v["overlay"] for v in c.values()) and c,
            15.0,
            "both cameras marked FROZEN",
        )
        assert all(v["age"] >= 1.0 for v in frozen.values())  # the text has one decimal: 1.04 s reads "1.0 s"
        assert page.inner_text("#cameras figure[data-camera='head'] .camera-frozen").startswith("FROZEN")
        page.screenshot(path=str(screenshot_dir / "console-cameras-frozen.png"))
        assert not pages.errors, pages.errors
    finally:
        bridge.kill()
        server.stop()

"""The 3D view (viser) embedded in the console renders the lab with the Fetch in it, moving with the robot.

Also takes the documentation screenshots (console, 3D view) and prints the
proposal -> on-screen latency of the real proposals it saw as BENCH lines.
"""

from __future__ import annotations

import io
import time

import msgspec
import numpy as np
import PIL.Image as PIL
import pytest
import zstandard
from playwright.sync_api import TimeoutError as PlaywrightTimeout

from tests.browser.lab import log_in, operator_url, start_robot, start_server, wait_robot_state
from tests.integration.bridge_rig import wait_until

ROBOT = "b-viewed"


@pytest.fixture(scope="module")
def server(tmp_path_factory):
    server = start_server(tmp_path_factory.mktemp("view"), scene_enabled=True, scene_port=0)
    bridge = start_robot(server, ROBOT)
    yield server
    bridge.stop()
    server.stop()


def pixels(png: bytes) -> np.ndarray:
    return np.asarray(PIL.open(io.BytesIO(png)).convert("RGB")).astype(np.int16)


def is_rendered(img: np.ndarray) -> bool:
    """Not blank: a lit scene has many colours and contrast, an empty canvas has neither.

    The lit floor fills most of the view, so the mean is well above the near-black of a
    canvas whose lights and environment are still loading.
    """
    colours = len(np.unique(img.reshape(-1, 3) // 8, axis=0))
    return float(img.std()) > 12.0 and colours > 60 and float(img.mean()) > 45.0


def viser_notice_shown(frame) -> bool:
    # viser's client warns about software WebGL (SwiftShader) in a notification over the view's top left;
    # LabScene hides it (server/scene.py, _hide_software_webgl_notice).
    return frame.locator("#webgl-software-rendering").is_visible()


def approve_by_key(page, timeout: float = 30.0) -> None:
    """Press Enter until the console sends the approval and the server accepts it. With a software-WebGL
    view rendering, a loaded machine can leave the page NOT LIVE for a moment, and the console then
    rightly refuses to send (docs/UI.md "Not live"); an operator would press again."""
    deadline = time.monotonic() + timeout
    while True:
        page.wait_for_selector("#stale", state="hidden", timeout=timeout * 1000)
        try:
            with page.expect_response("**/approve", timeout=5_000) as approved:
                page.keyboard.press("Enter")
        except PlaywrightTimeout:
            if time.monotonic() > deadline:
                raise AssertionError(
                    f"Enter sent no approval; the page says {page.inner_text('#refusal-text')!r}"
                ) from None
            continue
        assert approved.value.ok, f"approval refused: {approved.value.status} {approved.value.text()}"
        return


def shot(page, selector: str) -> np.ndarray:
    # A clipped page screenshot: an element screenshot waits for the element to be "stable",
    # which a continuously rendering WebGL canvas on a busy machine may never be in time.
    box = page.locator(selector).first.bounding_box()
    return pixels(page.screenshot(clip=box, timeout=30_000))


def pixel_change(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Pixels that differ between two shots of the view, over the area both cover
    (the view's box can shift by a few pixels when the panels below it reflow)."""
    h, w = min(a.shape[0], b.shape[0]), min(a.shape[1], b.shape[1])
    return np.abs(a[:h, :w] - b[:h, :w]).sum(axis=2) > 60


def shot_until_rendered(page, selector: str, timeout: float = 60.0) -> np.ndarray:
    images = []
    wait_until(
        lambda: is_rendered(images.append(shot(page, selector)) or images[-1]),
        timeout,
        "a rendered 3D view",
        poll=0.5,
    )
    return images[-1]


class SceneLabels:
    """The 3D view's label texts as viser's client in the page received them over its WebSocket.

    viser draws labels into the WebGL canvas (no DOM text), so the test reads what the client was told to
    draw: each binary frame is [8 B size][8 B compressed size][zstd msgpack {"messages": [...]}][buffers]
    (viser/infra/_infra.py); a LabelMessage creates a label, a SceneNodeUpdateMessage changes its text.
    """

    def __init__(self, page) -> None:
        self.text: dict[str, str] = {}
        page.on("websocket", self._attach)

    def _attach(self, ws) -> None:
        if "key=" in ws.url:  # the view's socket (the console's own carries no scene key)
            ws.on("framereceived", self._frame)

    def _frame(self, payload) -> None:
        if not isinstance(payload, bytes) or len(payload) < 16:
            return
        size, compressed = int.from_bytes(payload[:8], "little"), int.from_bytes(payload[8:16], "little")
        inner = zstandard.ZstdDecompressor().decompress(payload[16 : 16 + compressed], max_output_size=size)
        for m in msgspec.msgpack.decode(inner)["messages"]:
            if m.get("type") == "LabelMessage":
                self.text[m["name"]] = m["props"]["text"]
            elif m.get("type") == "SceneNodeUpdateMessage" and "text" in m.get("updates", {}):
                self.text[m["name"]] = m["updates"]["text"]


def assert_3d_otp_agrees_with_the_panel(console, labels: SceneLabels, timeout: float = 20.0) -> None:
    """While a proposal is open the panel shows its OTP ("MIDDLE 80%"), and the 3D label the same."""
    seen: list[tuple[str, str, str | None]] = []

    def agree() -> bool:
        panel = console.inner_text("#otp-estimate").strip()
        seen.append((panel, console.inner_text("#otp-source").strip(), labels.text.get("/lab/otp/label")))
        return seen[-1][2] == f"OTP {panel}"

    wait_until(
        agree, timeout, f"the 3D OTP label to read as the panel's OTP (last seen {seen[-1:]})", poll=0.3
    )
    panel, source, _ = seen[-1]
    assert source == "(the proposal's)", f"the panel's OTP is not the open proposal's: {panel} {source}"
    card = console.inner_text("#proposal-otp").strip()
    assert panel.startswith(card), f"the card's OTP {card!r} differs from the panel's {panel!r}"


def test_3d_view_shows_the_fetch_moving_with_the_robot(pages, server, screenshot_dir):
    console = pages.open(operator_url(server, ROBOT))
    labels = SceneLabels(console)  # before the view's client connects (it loads after the page)
    # From the first paint a still of the lab covers the view (4 s after the view's frame loads at the soonest).
    assert console.locator("#scene-static").is_visible() and is_rendered(shot(console, "#scene"))
    console.wait_for_selector("#lease-text:text('You have control')")
    log_in(console, "Ada Lovelace")
    console.fill("#participant-code", "P07")
    console.click("#session-form button[type=submit]")
    console.wait_for_selector("#hdr-participant:text('P07')")
    console.click("#stage-buttons [data-stage='Assembly']")
    console.wait_for_selector(
        "#proposal-card[data-status='pending'] #proposal-primitive:text('Approach')", timeout=20_000
    )
    console.wait_for_function("() => document.querySelector('#scene').src.startsWith('http')")
    # The still of the lab went once the live view could have painted (scene_link.js).
    console.wait_for_selector("#scene-static", state="hidden", timeout=60_000)
    assert not console.locator("#scene-static-note").is_visible()
    at_storage = shot_until_rendered(console, "#scene")

    # An operator who clicked into the 3D view gets the keys back once the pointer leaves it.
    box = console.locator("#scene").bounding_box()
    console.mouse.click(box["x"] + box["width"] / 2, box["y"] + box["height"] / 2)
    console.mouse.move(box["x"] - 20, box["y"] + 50, steps=4)
    console.wait_for_function("() => document.activeElement !== document.querySelector('#scene')")
    console.keyboard.press("1")
    approve_by_key(console)
    wait_robot_state(
        server,
        ROBOT,
        lambda s: s["primitive"] is None and s["base_x"] < -1.4,
        timeout=60,  # the approach takes ~3 s at 2x; a loaded CI machine has needed more than 30
        what="the robot at the participant",
    )
    console.wait_for_selector(
        "#proposal-card[data-status='pending'] #proposal-primitive:text('Reach')", timeout=20_000
    )
    time.sleep(1.0)  # the scene flushes at 30 Hz; the browser needs a few frames
    at_participant = shot_until_rendered(console, "#scene")
    assert_3d_otp_agrees_with_the_panel(console, labels)  # the Reach proposal is open

    # The robot drove ~1.5 m: pixels changed where it was and where it is now, and the
    # changed area holds the Fetch's white shell (bright, unsaturated pixels).
    changed = pixel_change(at_storage, at_participant)
    assert changed.mean() > 0.002, f"only {changed.mean():.4%} of the view changed when the robot moved"
    shell = at_storage[: changed.shape[0], : changed.shape[1]]
    bright = (shell.min(axis=2) > 165) & (shell.max(axis=2) - shell.min(axis=2) < 30)
    assert (bright & changed).sum() > 150, "no white Fetch body where the robot was"
    # The observer's label arrives in the episode list (posted as the observer page would).
    session_id = server.robot(ROBOT)["session_id"]
    label = {"quality": "GOOD", "handover_type": "ROBOT TO HUMAN", "notes": "smooth approach"}
    assert (
        server.post(f"/api/sessions/{session_id}/episodes/0/annotations", label, role="observer").status_code
        == 201
    )
    console.wait_for_selector("#episode-rows tr[data-episode='0'] .badge.GOOD")
    assert not viser_notice_shown(console.frame_locator("#scene")), (
        "the software-WebGL notice covers the view"
    )
    console.keyboard.press("1")  # the operator is about to change the reach to LEFT
    console.screenshot(path=str(screenshot_dir / "console.png"), full_page=True)

    console.keyboard.press("Enter")  # reach, at LEFT
    wait_robot_state(
        server,
        ROBOT,
        lambda s: s["arm_status"] == "REACHING" and s["progress"] > 0.6,
        timeout=30,
        what="the arm reaching",
    )
    time.sleep(1.0)
    reaching = shot_until_rendered(console, "#scene")
    arm_moved = pixel_change(reaching, at_participant)
    assert arm_moved.mean() > 0.0005, "the arm did not move in the view"
    PIL.fromarray(reaching.astype(np.uint8)).save(screenshot_dir / "scene.png")

    # Live proposals only (the first one was waiting before the page opened).
    shown = console.evaluate("window.__console.proposalsShown.filter(r => r.painted_at)")
    assert shown, "the console recorded no live proposal"
    in_dom = max(1000 * (r["shown_at"] - r["created_at"]) for r in shown)
    painted = max(1000 * (r["painted_at"] - r["created_at"]) for r in shown)
    print(
        f"\nBENCH browser_live_proposal_to_dom_max {in_dom:.1f} ms ({len(shown)} proposals, live server, 3D view on)"
    )
    print(
        f"BENCH browser_live_proposal_to_paint_max {painted:.1f} ms ({len(shown)} proposals, live server, 3D view on)"
    )

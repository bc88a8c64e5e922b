"""The operator console's 3D view in real Chromium (software WebGL): time to the first useful frame, frame rate.

A real `handover-console serve` with the viser view on and a sim robot (the browser tests' rig,
tests/browser/lab.py). Each run opens the console in a fresh browser context (cold cache) and
times, from `page.goto`, the first screenshot of the view that shows a lit scene (the browser
tests' `is_rendered`: contrast, many colours, not the near-black of a loading canvas): first with
the console as it is (the still of the lab, web/img/lab_static.jpg, covers the view until the live
view can have painted), then with the still removed (the live view's own first lit frame). Then it
counts animation frames inside the view's frame for `--fps-s` seconds: the rate the view redraws
at (three.js draws once per animation frame, so a slow software renderer lowers it).

    .venv/bin/python bench/bench_scene_first_frame.py [--runs 3] [--fps-s 5]
    .venv/bin/python bench/bench_scene_first_frame.py --save-still web/img/lab_static.jpg

`--save-still` remakes the still: the live view of the default lab before any robot reports.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.browser.conftest import CHROMIUM, CHROMIUM_ARGS  # noqa: E402
from tests.browser.lab import operator_url, start_robot, start_server  # noqa: E402
from tests.browser.test_console_view import is_rendered, shot  # noqa: E402

ROBOT = "bench-scene"
VIEWPORT = {"width": 1366, "height": 768}
COUNT_FRAMES = """(seconds) => new Promise((done) => {
  let frames = 0;
  const start = performance.now();
  const step = () => {
    frames += 1;
    if (performance.now() - start < seconds * 1000) requestAnimationFrame(step);
    else done(frames / ((performance.now() - start) / 1000));
  };
  requestAnimationFrame(step);
})"""


def scene_frame(page, port: int):
    for frame in page.frames:
        if f":{port}" in frame.url:
            return frame
    return None


# Injected by the browser (not subject to the page's CSP): the console without its still, to time the live view.
WITHOUT_STILL = """document.addEventListener("DOMContentLoaded", () => {
  for (const id of ["scene-static", "scene-static-note"]) document.getElementById(id)?.remove();
});"""


def one_run(browser, server, fps_s: float, timeout: float = 90.0, still: bool = True) -> tuple[float, float]:
    context = browser.new_context(viewport=VIEWPORT)
    if not still:
        context.add_init_script(WITHOUT_STILL)
    try:
        page = context.new_page()
        start = time.monotonic()
        page.goto(operator_url(server, ROBOT))
        page.wait_for_function(
            "() => document.querySelector('#scene').src.startsWith('http')", timeout=timeout * 1000
        )
        first = None
        while time.monotonic() - start < timeout:
            if is_rendered(shot(page, "#scene")):
                first = time.monotonic() - start
                break
            time.sleep(0.1)
        if first is None:
            raise SystemExit(f"no rendered frame within {timeout:.0f} s")
        port = int(page.eval_on_selector("#scene", "el => new URL(el.src).port"))
        frame = scene_frame(page, port)
        fps = float(frame.evaluate(COUNT_FRAMES, fps_s)) if frame else float("nan")
        return first, fps
    finally:
        context.close()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--fps-s", type=float, default=5.0)
    parser.add_argument("--save-still", type=Path, help="remake the console's still of the lab and exit")
    args = parser.parse_args()
    if args.save_still:
        save_still(args.save_still)
        return
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        server = start_server(Path(tmp), scene_enabled=True, scene_port=0)
        bridge = start_robot(server, ROBOT)
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, timeout=90_000)
                results = [one_run(browser, server, args.fps_s) for _ in range(args.runs)]
                live = [one_run(browser, server, args.fps_s, still=False) for _ in range(args.runs)]
                browser.close()
        finally:
            bridge.stop()
            server.stop()
    for what, runs in (("console (still first)", results), ("live view alone", live)):
        for i, (first, fps) in enumerate(runs):
            print(f"{what} run {i + 1}: first rendered frame {first:.2f} s after goto, {fps:.1f} frames/s")
    for name, runs in (("scene_first_frame_s", results), ("scene_live_first_frame_s", live)):
        firsts = [r[0] for r in runs]
        print(f"BENCH {name} median={statistics.median(firsts):.2f} max={max(firsts):.2f} runs={len(firsts)}")
    rates = [r[1] for r in results + live]
    print(
        f"BENCH scene_fps median={statistics.median(rates):.1f} min={min(rates):.1f} over {args.fps_s:.0f} s"
    )


def save_still(path: Path) -> None:
    """The live view of the default lab before any robot reports (viser's panel cropped off the top)."""
    import io

    import PIL.Image as PIL
    from playwright.sync_api import sync_playwright

    from server.scene import LabScene
    from tests.browser.test_console_view import pixels
    from tests.integration.bridge_rig import wait_until

    with LabScene(port=0) as scene, sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, timeout=90_000)
        page = browser.new_context(viewport={"width": 760, "height": 560}).new_page()
        page.goto(scene.browser_url)
        wait_until(lambda: is_rendered(pixels(page.screenshot())), 90, "a rendered 3D view", poll=0.2)
        time.sleep(5.0)  # the meshes and the placeholder pose settle
        image = PIL.open(io.BytesIO(page.screenshot())).convert("RGB")
        image.crop((0, 60, image.width, image.height)).save(path, quality=80, optimize=True)
        browser.close()
    print(f"wrote {path}")


if __name__ == "__main__":
    main()

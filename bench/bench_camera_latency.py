"""Camera -> screen latency in real Chromium: the sim robot's capture stamp to the frame painted in the console.

A real `handover-console serve` and a sim bridge process (the browser tests' rig, tests/browser/lab.py) on
one machine, so the robot's stamp and the page's clock are the same wall clock. The console polls each
camera's newest JPEG every 0.2 s (web/js/operator/cameras.js) and records, per new frame, when its image
was decoded (`shown_at`) and the next animation frame after it (`painted_at`). Latency = painted_at -
stamp. The stamp is the capture instant, before the robot draws and encodes the frame, so the figure
includes the drawing and JPEG encoding, Zenoh, the server's newest-frame cache, the page's poll wait
(uniform over 0-0.2 s), the HTTP round trip, the decode and the paint.

    .venv/bin/python bench/bench_camera_latency.py [--seconds 60]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from tests.browser.conftest import CHROMIUM, CHROMIUM_ARGS  # noqa: E402
from tests.browser.lab import operator_url, start_robot, start_server  # noqa: E402

ROBOT = "bench-cams"
VIEWPORT = {"width": 1366, "height": 768}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=60.0, help="how long to collect frames")
    args = parser.parse_args()
    from playwright.sync_api import sync_playwright

    with tempfile.TemporaryDirectory() as tmp:
        server = start_server(Path(tmp))
        bridge = start_robot(server, ROBOT)
        try:
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, timeout=90_000)
                page = browser.new_context(viewport=VIEWPORT).new_page()
                page.goto(operator_url(server, ROBOT))
                page.wait_for_function("() => window.__console && window.__console.camerasShown.length > 4")
                page.evaluate(
                    "() => { window.__console.camerasShown.length = 0; }"
                )  # drop the start-up frames
                time.sleep(args.seconds)
                records = page.evaluate("window.__console.camerasShown.filter(r => r.painted_at)")
                browser.close()
        finally:
            bridge.stop()
            server.stop()
    if not records:
        raise SystemExit("no camera frame was painted")
    painted = np.array([r["painted_at"] - r["stamp"] for r in records]) * 1000
    shown = np.array([r["shown_at"] - r["stamp"] for r in records]) * 1000
    cameras = sorted({r["camera"] for r in records})
    per_s = len(records) / args.seconds
    print(f"{len(records)} frames painted in {args.seconds:.0f} s ({per_s:.1f}/s over {', '.join(cameras)})")
    for name, values in (("decoded", shown), ("painted", painted)):
        p50, p99 = np.percentile(values, 50), np.percentile(values, 99)
        print(f"BENCH camera_to_{name}_ms p50={p50:.1f} p99={p99:.1f} max={values.max():.1f} n={len(values)}")


if __name__ == "__main__":
    main()

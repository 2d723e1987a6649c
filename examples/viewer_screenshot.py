"""Screenshots of a run's recording in Rerun's real web viewer, on a machine without a display.

    python examples/viewer_screenshot.py runs/crossing --time 42 --out crossing.png

serves ``DIR/run.rrd`` with Rerun's web viewer on 127.0.0.1 (as ``hmas-mj view DIR --web`` does), opens it
in headless Chromium through Playwright, waits for the viewer to load the recording, sets the time
cursor to ``--time`` by clicking the time bar, and saves a PNG. Needs ``pip install playwright`` and a
Chromium (Debian: ``apt-get install chromium``; Playwright's own download works too where it can reach
its servers). Chromium draws the viewer with SwiftShader (software WebGL) here: the viewer's banner says
"Software rasterizer", and loading takes 20-40 s on 2 cores. See docs/recordings.md.

The time bar is found where the viewer puts it with its side panels folded (the recording's default
blueprint): between about 18.6 % and 86.9 % of the window's width, 15 px above the bottom edge. A
viewer version that lays out its time panel otherwise needs those two fractions changed.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

from hmas_mj.cli.main import free_port, viewer_command, web_viewer_url

_BAR = (0.1856, 0.8694)  # the time bar's ends, fractions of the window's width
_BAR_FROM_BOTTOM = 15  # [px]
# Software WebGL (no GPU, no display); no sandbox because these machines run everything as root.
_CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--ignore-gpu-blocklist"]


def _duration(run_dir: Path) -> float:
    """The recorded run's length [s] (the time bar spans the recording)."""
    import numpy as np

    with np.load(run_dir / "trajectory.npz") as tr:
        t = tr["time"]
    return float(t[-1] - t[0]) if len(t) > 1 else 0.0


def _wait_for(url: str, timeout: float) -> None:
    end = time.monotonic() + timeout
    while True:
        try:
            with urllib.request.urlopen(url, timeout=2) as r:
                if r.status == 200:
                    return
        except OSError:
            if time.monotonic() > end:
                raise
        time.sleep(0.5)


def shoot(run_dir: Path, out: Path, at: float | None, size: tuple[int, int], load: float, port: int,
          chromium: str | None) -> None:  # fmt: skip
    """Serve ``run_dir``'s recording, open it in headless Chromium and save a screenshot to ``out``."""
    from playwright.sync_api import sync_playwright

    port, grpc = free_port(port), free_port(9876)
    # Its own process group: `python -m rerun` starts the viewer binary as a child, which a plain
    # terminate() of the wrapper would leave serving (and spinning a core) after the script ends.
    server = subprocess.Popen(viewer_command(run_dir / "run.rrd", web=True, port=port, grpc=grpc),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              start_new_session=True)  # fmt: skip
    try:
        _wait_for(f"http://127.0.0.1:{port}/", 30.0)
        url = web_viewer_url(port, grpc)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=_CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": size[0], "height": size[1]})
            page.goto(url)
            time.sleep(load)  # the viewer gives no signal that the recording has loaded
            if at is not None:
                frac = min(max(at / max(_duration(run_dir), 1e-9), 0.0), 1.0)
                x = size[0] * (_BAR[0] + frac * (_BAR[1] - _BAR[0]))
                page.mouse.click(x, size[1] - _BAR_FROM_BOTTOM)
                time.sleep(min(load, 10.0))
            page.screenshot(path=str(out))
            browser.close()
    finally:
        os.killpg(server.pid, signal.SIGTERM)
        server.wait(10)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path, help="a run folder with run.rrd")
    ap.add_argument("--out", type=Path, required=True, help="the PNG to write")
    ap.add_argument("--time", type=float, help="simulation time to show [s] (default: the end)")
    ap.add_argument("--size", default="1600x900", help="window size WxH in pixels (default 1600x900)")
    ap.add_argument("--load", type=float, default=40.0, help="seconds to let the viewer load (default 40)")
    ap.add_argument("--port", type=int, default=9090, help="the web viewer's port (default 9090)")
    ap.add_argument("--chromium", default=shutil.which("chromium") or shutil.which("chromium-browser"),
                    help="Chromium's executable (default: chromium on PATH, else Playwright's)")  # fmt: skip
    a = ap.parse_args(argv)
    if not (a.run_dir / "run.rrd").is_file():
        print(f"{a.run_dir}: no run.rrd (run with output.rrd = true)", file=sys.stderr)
        return 2
    w, h = (int(v) for v in a.size.lower().split("x"))
    shoot(a.run_dir, a.out, a.time, (w, h), a.load, a.port, a.chromium)
    print(json.dumps({"screenshot": str(a.out), "time": a.time}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

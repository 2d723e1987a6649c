"""Screenshots of a run's recording in Rerun's real web viewer, on a machine without a display.

    python examples/viewer_screenshot.py runs/crossing --time 51 --out crossing.png

serves ``DIR/run.rrd`` as ``hmas-mj view DIR --web`` does (Rerun's web viewer on 127.0.0.1, the recording
as a file over HTTP), opens it in headless Chromium through Playwright, waits until the viewer reports
the recording loaded, moves the time cursor to ``--time`` (default: the middle of the first encounter,
the blueprint's time selection; the end where there is none), checks that the cursor is there, and
saves a PNG. It exits 1, saving nothing, when the viewer has not loaded the recording within ``--load``
seconds or does not take the time. Needs ``pip install playwright`` and a Chromium (Debian: ``apt-get
install chromium``; Playwright's own download works too where it can reach its servers). Chromium draws
the viewer with SwiftShader (software WebGL) here: the viewer's banner says "Software rasterizer", and
a 100 s run loads in about 25 s on 2 cores. See docs/recordings.md.

The viewer is asked through its page's handle (``window._handle``), with the messages of Rerun's Viewer
Control API (``viewer_control.proto``: ``GetViewerState``, ``SetTimeCursor``), encoded here by hand for
rerun-sdk 0.41 (the version pyproject.toml pins; the API is marked experimental, so a new version may
renumber it, and this script then fails rather than saving a wrong picture).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
import time
import urllib.request
from pathlib import Path

from hmas_mj.cli.view import free_port, serve_web

# Software WebGL (no GPU, no display); no sandbox because these machines run everything as root.
_CHROMIUM_ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
                  "--ignore-gpu-blocklist"]  # fmt: skip
_CONTROL = "async (req) => Array.from(await window._handle.viewer_control(new Uint8Array(req)))"
_STATE = "() => Array.from(window._handle.viewer_state())"


# ---- the few protobuf messages of the Viewer Control API this needs (wire format, by hand) ------------


def _varint(n: int) -> bytes:
    out = bytearray()
    while True:
        low, n = n & 0x7F, n >> 7
        out.append(low | (0x80 if n else 0))
        if not n:
            return bytes(out)


def _message(number: int, payload: bytes) -> bytes:
    return _varint(number << 3 | 2) + _varint(len(payload)) + payload


def _decode(data: bytes) -> dict[int, list]:
    """A message's fields by number, each a list of values: ints (varints), or bytes (length-delimited:
    a string or a nested message; :func:`_text` and :func:`_decode` read them on)."""
    fields: dict[int, list] = {}
    i = 0

    def varint() -> int:
        nonlocal i
        value, shift = 0, 0
        while True:
            byte = data[i]
            i += 1
            value |= (byte & 0x7F) << shift
            shift += 7
            if byte < 0x80:
                return value

    while i < len(data):
        key = varint()
        number, wire = key >> 3, key & 7
        if wire == 0:
            value: int | bytes = varint()
        elif wire == 2:
            size = varint()
            value, i = data[i : i + size], i + size
        elif wire in (1, 5):
            size = 8 if wire == 1 else 4
            value, i = data[i : i + size], i + size
        else:
            raise ValueError(f"protobuf wire type {wire}: not a Viewer Control message")
        fields.setdefault(number, []).append(value)
    return fields


def _text(value: bytes) -> str:
    return value.decode("utf-8", "replace")


def _set_time(timeline: str, nanoseconds: int) -> bytes:
    """ViewerControlRequest { set_time_cursor (6): { timeline (2): { name (1) }, time (3): { time (1) } } }"""
    request = _message(2, _message(1, timeline.encode())) + _message(
        3, _varint(1 << 3) + _varint(nanoseconds)
    )
    return _message(6, request)


def _recording_state(state: bytes, timeline: str) -> tuple[bool, int | None, int | None]:
    """From GetViewerStateResponse: (still loading, the timeline's last time, the cursor's time on it) for
    the first open recording; loading (7) lists sources not yet read to their end."""
    top = _decode(state)
    loading = bool(top.get(7))
    for rec in top.get(3, []):
        rec_fields = _decode(rec)
        end = cursor = None
        for tl in rec_fields.get(2, []):  # ViewerTimeline: timeline (1) {name (1)}, time_range (3) {max (2)}
            tl_fields = _decode(tl)
            if _text(_decode(tl_fields[1][0])[1][0]) == timeline and 3 in tl_fields:
                end = _decode(tl_fields[3][0]).get(2, [0])[0]
        for cur in rec_fields.get(3, []):  # TimeCursor: timeline (1), time (3) {time (1)}
            cur_fields = _decode(cur)
            if _text(_decode(cur_fields[1][0])[1][0]) == timeline and 3 in cur_fields:
                cursor = _decode(cur_fields[3][0]).get(1, [0])[0]
        return loading, end, cursor
    return True, None, None


# ---- the screenshot -----------------------------------------------------------------------------------


def _run_times(run_dir: Path) -> tuple[float, float]:
    """[s] the recorded run's end and the time to show by default (the first encounter's middle)."""
    import numpy as np

    from hmas_mj.viz.recording import first_encounter

    with np.load(run_dir / "trajectory.npz") as tr:
        arrays = dict(tr)
    t = arrays["time"]
    window = first_encounter(arrays, t)
    end = float(t[-1]) if len(t) else 0.0
    return end, end if window is None else 0.5 * (window[0] + window[1])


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


class NotLoadedError(RuntimeError):
    """The viewer did not load the recording, or did not take the time asked for, in time."""


def shoot(run_dir: Path, out: Path, at: float, size: tuple[int, int], load: float, port: int,
          chromium: str | None) -> float:  # fmt: skip
    """Serve ``run_dir``'s recording, open it in headless Chromium, wait for it to load, move the cursor
    to ``at`` [s] and save a screenshot to ``out``; returns the cursor's time [s] as the viewer reports it."""
    from playwright.sync_api import TimeoutError as PlaywrightTimeout
    from playwright.sync_api import sync_playwright

    port = free_port(port)
    with serve_web(run_dir / "run.rrd", port, quiet=True) as (url, _viewer):
        _wait_for(f"http://127.0.0.1:{port}/", 30.0)
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, args=_CHROMIUM_ARGS)
            page = browser.new_page(viewport={"width": size[0], "height": size[1]})
            page.goto(url)
            deadline = time.monotonic() + load
            late = f"the viewer had not loaded {run_dir / 'run.rrd'} after {load:g} s"
            try:
                page.wait_for_function("() => window._handle !== undefined", timeout=1000 * load)
            except PlaywrightTimeout as e:
                raise NotLoadedError(late) from e
            while True:  # loaded: the file read to its end and the timeline there
                loading, end, _ = _recording_state(bytes(page.evaluate(_STATE)), "sim_time")
                if not loading and end is not None:
                    break
                if time.monotonic() > deadline:
                    raise NotLoadedError(late)
                time.sleep(1.0)
            target = min(round(at * 1e9), end)
            page.evaluate(_CONTROL, list(_set_time("sim_time", target)))
            cursor = None
            while time.monotonic() < deadline + 30.0:
                _, _, cursor = _recording_state(bytes(page.evaluate(_STATE)), "sim_time")
                if cursor == target:
                    break
                time.sleep(0.5)
            if cursor != target:
                raise NotLoadedError(f"the viewer's time cursor is at {cursor} ns, not at {target} ns")
            time.sleep(3.0)  # a few frames for the views to draw the new time
            page.screenshot(path=str(out))
            browser.close()
        return target / 1e9


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir", type=Path, help="a run folder with run.rrd")
    ap.add_argument("--out", type=Path, required=True, help="the PNG to write")
    ap.add_argument("--time", type=float, help="simulation time to show [s] (default: the first encounter)")
    ap.add_argument("--size", default="1600x900", help="window size WxH in pixels (default 1600x900)")
    ap.add_argument("--load", type=float, default=180.0,
                    help="seconds the viewer may take to load the recording (default 180)")  # fmt: skip
    ap.add_argument("--port", type=int, default=9090, help="the web viewer's port (default 9090)")
    ap.add_argument("--chromium", default=shutil.which("chromium") or shutil.which("chromium-browser"),
                    help="Chromium's executable (default: chromium on PATH, else Playwright's)")  # fmt: skip
    a = ap.parse_args(argv)
    if not (a.run_dir / "run.rrd").is_file():
        print(f"{a.run_dir}: no run.rrd (run with output.rrd = true)", file=sys.stderr)
        return 2
    w, h = (int(v) for v in a.size.lower().split("x"))
    end, default = _run_times(a.run_dir)
    at = default if a.time is None else a.time
    if not 0.0 <= at <= end:
        print(f"--time {at:g}: outside the recording (0 to {end:g} s)", file=sys.stderr)
        return 2
    try:
        shown = shoot(a.run_dir, a.out, at, (w, h), a.load, a.port, a.chromium)
    except NotLoadedError as e:
        print(f"viewer_screenshot: {e}; no screenshot saved", file=sys.stderr)
        return 1
    print(json.dumps({"screenshot": str(a.out), "time": shown}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

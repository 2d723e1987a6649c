"""The frames docs/video.md shows: each obstacle scenario at its closest approach, through the overview,
top-down and follow cameras, 1280x720 with the default annotations, put side by side at half size.

    python examples/encounter_frames.py --out docs/figures [--quality standard]

runs each scenario for 60 s (the closest approach of every shipped obstacle scenario falls before),
finds the step where an obstacle comes nearest its required distance to an agent (the run's own
distances), renders the three stills there (``hmas_mj.viz.video.still_frame``) and writes
``frames_<scenario>.png`` (1920x360) into ``--out``. About a minute on 2 cores.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from hmas_mj.cli.main import main as hmas
from hmas_mj.viz.figures import distance_margins
from hmas_mj.viz.video import still_frame

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ("obstacle_low_speed_crossing", "obstacle_medium_speed_cutin", "obstacle_high_speed_headon")
CAMERAS = ("overview", "top_down", "follow")


def closest_approach(run: Path) -> float:
    """[s] the step at which an obstacle comes nearest an agent's required distance."""
    with np.load(run / "trajectory.npz") as tr:
        arrays = dict(tr)
    _, obstacle = distance_margins(arrays)
    return float(arrays["time"][int(np.nanargmin(np.nanmin(obstacle, axis=1)))])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", type=Path, required=True, help="folder for frames_<scenario>.png")
    ap.add_argument("--quality", default="standard", help="draft, standard or paper (default standard)")
    a = ap.parse_args(argv)
    a.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmp:
        for name in SCENARIOS:
            run = Path(tmp) / name
            args = ["run", str(ROOT / "scenarios" / f"{name}.toml"), "--out", str(run), "--quiet", "--set",
                    "run.duration=60", "--set", "run.eval_window=[0.0,60.0]", "--set", "output.figures=false",
                    "--set", "output.rrd=false"]  # fmt: skip
            if hmas(args) != 0:
                return 1
            at = closest_approach(run)
            frames = [still_frame(run, at, camera=c, size=(1280, 720), quality=a.quality)[0] for c in CAMERAS]
            halves = [Image.fromarray(f).resize((640, 360), Image.LANCZOS) for f in frames]
            sheet = Image.new("RGB", (1920, 360))
            for j, im in enumerate(halves):
                sheet.paste(im, (640 * j, 0))
            path = a.out / f"frames_{name}.png"
            sheet.save(path, optimize=True)
            print(f"{path}  (t = {at:.2f} s: {', '.join(CAMERAS)})")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

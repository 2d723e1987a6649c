"""What a video frame or a still carries on top of the rendered scene (``output.annotate``): the time stamp,
each agent's label, a ring of its colour at least ``MIN_MARK`` px across, and a small legend.

Drawn in 2-D on the finished frame (Pillow, the font matplotlib ships), at positions projected through the
camera MuJoCo rendered the frame with (``MjvScene.camera[0]``: its position, axes and frustum), so a
label sits on its vehicle at any zoom. A 1280x720 overview of two layers 20 m apart draws a 0.5 m
quadrotor about 8 px wide: its marker (a ring of the agent's colour) keeps it legible without zooming the
camera in past the team. The geometry of what was drawn comes back as :class:`Marks` (the framing test
reads it).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from types import SimpleNamespace
from typing import Any

import numpy as np

#: MuJoCo's ``MjvGLCamera`` of a rendered scene, or anything with its fields (pos, forward, up, frustum_top,
#: frustum_near, orthographic): this module draws, it does not import the physics (tests/test_layers.py)
GLCamera = Any
MIN_MARK = 12.0  # [px] every vehicle in the frame is ringed at least this wide, whatever the zoom
_LABELLED = 16  # agents' names are written for teams up to this size (a swarm gets its markers only)


@dataclass(frozen=True)
class Marks:
    """Where the annotations went [px, x right, y down]: each agent's mark (centre (N, 2) and the radius
    (N,) of its ring, NaN for an agent off the frame), each label's box and the time stamp's and legend's
    boxes (x0, y0, x1, y1); the frame's size."""

    centres: np.ndarray
    radii: np.ndarray
    labels: list[tuple[float, float, float, float]]
    time_box: tuple[float, float, float, float]
    legend_box: tuple[float, float, float, float] | None
    size: tuple[int, int]
    camera: SimpleNamespace  # the rendering camera: pos, forward, up, frustum_top, frustum_near, orthographic


def project_pixels(
    glcam: GLCamera, points: np.ndarray, radii: np.ndarray, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel centres (M, 2), the pixel radius (M,) of a sphere of ``radii`` [m] at each point, and whether
    each is in front of the camera, for ``glcam`` (MuJoCo's camera of the rendered scene) on a frame of
    ``size`` (width, height) [px]."""
    width, height = size
    aspect = width / height
    fwd, up = np.asarray(glcam.forward, float), np.asarray(glcam.up, float)
    right = np.cross(fwd, up)
    rel = np.asarray(points, float) - np.asarray(glcam.pos, float)
    x, y, z = rel @ right, rel @ up, rel @ fwd
    top = float(glcam.frustum_top)
    if glcam.orthographic:
        ndc_x, ndc_y, per_m = x / (top * aspect), y / top, np.full(len(rel), 1.0 / top)
        ahead = np.ones(len(rel), bool)
    else:
        ahead = z > 1e-6
        depth = np.where(ahead, z, np.inf)
        scale = float(glcam.frustum_near) / top
        ndc_x, ndc_y, per_m = x / depth * scale / aspect, y / depth * scale, scale / depth
    centres = np.stack([(ndc_x + 1.0) * 0.5 * width, (1.0 - ndc_y) * 0.5 * height], axis=1)
    return centres, np.asarray(radii, float) * per_m * 0.5 * height, ahead


@lru_cache(maxsize=8)
def _font(px: int):  # noqa: ANN202 - a PIL font
    from matplotlib import font_manager
    from PIL import ImageFont

    return ImageFont.truetype(font_manager.findfont("DejaVu Sans"), px)


def annotate(
    frame: np.ndarray, glcam: GLCamera, positions: np.ndarray, extents: np.ndarray,
    names: list[str], colours: np.ndarray, time: float,
    legend: list[tuple[str, tuple[float, float, float, float]]] | None,
) -> tuple[np.ndarray, Marks]:  # fmt: skip
    """``frame`` (H, W, 3) with the time stamp, the agents' markers and labels, and ``legend`` (entries of
    a label and an RGBA colour; None: no legend) drawn on it; and where each went.

    Args:
        glcam: the camera the frame was rendered with (``renderer.scene.camera[0]``).
        positions: (N, 3) the agents' output points [m]; ``extents`` (N,) their body radii [m].
        colours: (N, 3) their RGB in 0..1.
        time: [s] of the run the frame shows.
    """
    from PIL import Image, ImageDraw

    height, width = frame.shape[:2]
    px = max(12, round(height / 40))  # 18 px at 720
    font, small, tiny = _font(px), _font(max(10, round(0.8 * px))), _font(max(9, round(0.7 * px)))
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image, "RGBA")
    centres, body, ahead = project_pixels(glcam, positions, extents, (width, height))
    radii = np.maximum(body, MIN_MARK / 2) + 2.0  # a ring just outside the body, at least MIN_MARK across
    inside = (
        ahead
        & (centres[:, 0] >= 0)
        & (centres[:, 0] < width)
        & (centres[:, 1] >= 0)
        & (centres[:, 1] < height)
    )
    rgb = [tuple(int(round(255 * c)) for c in col[:3]) for col in colours]
    line = max(2, round(px / 9))
    for i in np.nonzero(inside)[0]:  # a ring of the agent's colour: its place at any zoom
        cx, cy, r = centres[i, 0], centres[i, 1], radii[i]
        draw.ellipse((cx - r, cy - r, cx + r, cy + r), outline=(*rgb[i], 255), width=line)
    labels: list[tuple[float, float, float, float]] = []
    if len(names) <= _LABELLED:
        for i in np.nonzero(inside)[0]:
            box = _label_box(draw, names[i], small, centres[i], radii[i], (width, height), labels)
            draw.rectangle(box, fill=(255, 255, 255, 170))
            draw.text((box[0] + 2, box[1]), names[i], font=small, fill=(*rgb[i], 255))
            labels.append(box)
    stamp = f"t = {time:.2f} s"
    x0, y0 = px // 2, px // 2
    tb = draw.textbbox((x0 + 4, y0 + 2), stamp, font=font)
    time_box = (x0, y0, tb[2] + 4, tb[3] + 4)
    draw.rectangle(time_box, fill=(255, 255, 255, 200))
    draw.text((x0 + 4, y0 + 2), stamp, font=font, fill=(20, 20, 20, 255))
    legend_box = _legend(draw, legend, tiny, (width, height)) if legend else None
    cam = SimpleNamespace(pos=np.array(glcam.pos), forward=np.array(glcam.forward), up=np.array(glcam.up),
                          frustum_top=float(glcam.frustum_top), frustum_near=float(glcam.frustum_near),
                          orthographic=int(glcam.orthographic))  # fmt: skip
    rings = np.where(inside, radii, np.nan)
    marks = Marks(centres, rings, labels, time_box, legend_box, (width, height), cam)
    return np.asarray(image), marks


def _label_box(
    draw,
    text: str,
    font,
    centre: np.ndarray,
    radius: float,
    size: tuple[int, int],
    taken: list[tuple[float, float, float, float]],
) -> tuple[float, float, float, float]:  # noqa: ANN001
    """The label's box: right of the mark, moved inside the frame where it would cross an edge, and down
    (then up) past the labels already placed (``taken``) where it would cover one (the two layers of a
    top-down view put a UAV over its UGV)."""
    l, t, r, b = draw.textbbox((0, 0), text, font=font)
    w, h = r - l + 4, b - t + 4
    x = centre[0] + radius + 3
    y = centre[1] - h / 2
    if x + w > size[0] - 2:  # the left side instead
        x = centre[0] - radius - 3 - w
    x = min(max(x, 2.0), size[0] - 2.0 - w)
    y0 = min(max(y, 2.0), size[1] - 2.0 - h)

    def clear(top: float) -> bool:
        return all(x >= b[2] or x + w <= b[0] or top >= b[3] or top + h <= b[1] for b in taken)

    for step in range(len(taken) + 1):
        for top in (y0 + step * h, y0 - step * h):
            if 2.0 <= top <= size[1] - 2.0 - h and clear(top):
                return (float(x), float(top), float(x + w), float(top + h))
    return (float(x), float(y0), float(x + w), float(y0 + h))


def _legend(draw, entries, font, size: tuple[int, int]) -> tuple[float, float, float, float]:  # noqa: ANN001
    """The legend in the bottom-left corner: a swatch and a label per entry, on a light box."""
    line_h = draw.textbbox((0, 0), "Ag", font=font)[3] + 6
    swatch = line_h - 8
    width = max(draw.textbbox((0, 0), label, font=font)[2] for label, _ in entries) + swatch + 18
    height = line_h * len(entries) + 8
    x0, y1 = 8.0, size[1] - 8.0
    y0 = y1 - height
    draw.rectangle((x0, y0, x0 + width, y1), fill=(255, 255, 255, 200))
    for k, (label, rgba) in enumerate(entries):
        y = y0 + 4 + k * line_h
        colour = tuple(int(round(255 * c)) for c in rgba[:3])
        draw.rectangle((x0 + 6, y + 4, x0 + 6 + swatch, y + 4 + swatch), fill=(*colour, 255))
        draw.text((x0 + 12 + swatch, y + 2), label, font=font, fill=(20, 20, 20, 255))
    return (x0, y0, x0 + width, y1)

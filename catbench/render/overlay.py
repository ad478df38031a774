"""Captions, legend and the crash mark, drawn onto rendered frames with Pillow.

Pillow comes with imageio (its image plugins need it) and with matplotlib, so text costs no new dependency;
its bundled scalable font needs no system fonts, and drawing a caption onto a frame takes well under a
millisecond, unlike rasterising each frame's text with matplotlib.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cache

import numpy as np

from catbench.sim.frames import CRASH_RGBA, EGO_RGBA, OPPONENT_RGBA, OUTSIDE_RGBA, VEHICLE_RGBA, VRU_RGBA

BORDER = 6
"""Width (px) of the magenta border on frames at and after the crash."""

LEGEND = (
    ("ego", EGO_RGBA),
    ("opponent", OPPONENT_RGBA),
    ("vehicle", VEHICLE_RGBA),
    ("ped./cyclist", VRU_RGBA),
    ("out of reach", OUTSIDE_RGBA),
    ("crash", CRASH_RGBA),
)


def _rgb(rgba: Sequence[float]) -> tuple[int, int, int]:
    return tuple(int(round(255 * c)) for c in rgba[:3])  # type: ignore[return-value]


@cache
def _font(size: int):
    from PIL import ImageFont

    return ImageFont.load_default(size=size)


@dataclass(frozen=True)
class Caption:
    """The text of one panel: `title` (scene, agent, generator) and `outcome` lines, shown on every frame."""

    title: str
    outcome: str


def annotate(frame: np.ndarray, caption: Caption, frame_index: int, crash: str | None, legend: bool = True):
    """A copy of `frame` with the caption on top, the time bottom right, the legend bottom left and, when
    `crash` is given (frames at and after the crash), a magenta border and the crash text."""
    from PIL import Image, ImageDraw

    h, w = frame.shape[:2]
    size = max(10, h // 34)
    font, small = _font(size), _font(max(9, size - 2))
    image = Image.fromarray(frame)
    draw = ImageDraw.Draw(image, "RGBA")
    pad = 4
    band = 2 * (size + pad) + pad
    draw.rectangle((0, 0, w, band), fill=(0, 0, 0, 170))
    draw.text((pad + 2, pad), caption.title, font=font, fill=(255, 255, 255))
    draw.text((pad + 2, pad + size + pad), caption.outcome, font=font, fill=(255, 230, 120))
    stamp = f"t = {frame_index / 10:.1f} s  (frame {frame_index})"
    tw = draw.textlength(stamp, font=small)
    draw.rectangle((w - tw - 3 * pad, h - size - 2 * pad, w, h), fill=(0, 0, 0, 150))
    draw.text((w - tw - 2 * pad, h - size - pad - 1), stamp, font=small, fill=(255, 255, 255))
    if legend:
        x = pad
        y = h - size - pad - 1
        for name, rgba in LEGEND:
            draw.rectangle((x, y + 2, x + size - 2, y + size), fill=_rgb(rgba))
            x += size + 2
            draw.text((x, y), name, font=small, fill=(235, 235, 235))
            x += int(draw.textlength(name, font=small)) + 3 * pad
    if crash is not None:
        magenta = _rgb(CRASH_RGBA)
        draw.rectangle((0, 0, w - 1, h - 1), outline=magenta, width=BORDER)
        tw = draw.textlength(crash, font=font)
        y0 = band + 2 * pad
        draw.rectangle(((w - tw) / 2 - 2 * pad, y0, (w + tw) / 2 + 2 * pad, y0 + size + 2 * pad), fill=magenta)
        draw.text(((w - tw) / 2, y0 + pad), crash, font=font, fill=(255, 255, 255))
    return np.asarray(image)


def side_by_side(left: np.ndarray, right: np.ndarray, gap: int = 4) -> np.ndarray:
    """Two panels of equal size next to each other, a dark gap between them (the width stays even)."""
    h = left.shape[0]
    spacer = np.full((h, gap, 3), 16, np.uint8)
    return np.concatenate([left, spacer, right], axis=1)

"""Captions, legend, speeds and the crash mark around rendered frames, drawn with Pillow.

The text sits in a band above and a band below the rendered scene (`bands`), never over it, so it hides no car.
Pillow comes with imageio (its image plugins need it) and with matplotlib, so text costs no new dependency; its
bundled scalable font needs no system fonts, and a caption takes well under a millisecond, unlike rasterising each
frame's text with matplotlib.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cache

import numpy as np

from catbench.sim.colors import CRASH, LEGEND, OPPONENT, rgb255

BORDER = 6
"""Width (px) of the magenta border on frames at and after the crash."""
PAD = 4


@cache
def _font(size: int):
    from PIL import ImageFont

    return ImageFont.load_default(size=size)


@dataclass(frozen=True)
class Layout:
    """A frame `height` pixels high: a band of two text lines above and below (`band` px each, even) and the
    rendered scene (`scene_height` px) between them; `size`: the font size (px)."""

    width: int
    height: int

    @property
    def size(self) -> int:
        return max(10, self.height // 34)

    @property
    def band(self) -> int:
        return 2 * (self.size + PAD) + PAD

    @property
    def scene_height(self) -> int:
        return self.height - 2 * self.band

    @property
    def viewport(self) -> tuple[int, int]:
        """(width, height) of the rendered scene."""
        return self.width, self.scene_height


@dataclass(frozen=True)
class Caption:
    """The text of one panel: `title` (scene, agent, generator) and `outcome` lines, shown on every frame."""

    title: str
    outcome: str


@dataclass(frozen=True)
class FrameText:
    """What changes per frame: the status line (speeds, camera note), and where an arrow at the scene's edge
    points to an opponent outside the picture (scene pixels; None: it is in the picture)."""

    status: str = ""
    pointer: tuple[float, float] | None = None


def _legend(draw, y: int, width: int, size: int) -> None:
    """Colour swatches and names on one line, the font shrunk until they fit `width`."""
    for s in range(size, 6, -1):
        font = _font(s)
        total = sum(s + 2 + draw.textlength(name, font=font) + 2 * PAD for name, _ in LEGEND)
        if total <= width - 2 * PAD:
            break
    x = PAD
    for name, rgba in LEGEND:
        draw.rectangle((x, y + 2, x + s - 2, y + s), fill=rgb255(rgba))
        x += s + 2
        draw.text((x, y), name, font=font, fill=(235, 235, 235))
        x += int(draw.textlength(name, font=font)) + 2 * PAD


def _pointer(draw, scene_top: int, w: int, h: int, target: tuple[float, float], size: int) -> None:
    """An orange arrow just inside the scene's edge, pointing from its centre towards `target` (scene px)."""
    cx, cy = 0.5 * w, 0.5 * h
    dx, dy = target[0] - cx, target[1] - cy
    if abs(dx) < 1e-6 and abs(dy) < 1e-6:
        return
    inset = 2 * size
    t = min((cx - inset) / abs(dx) if dx else math.inf, (cy - inset) / abs(dy) if dy else math.inf)
    tip = np.array([cx + t * dx, scene_top + cy + t * dy])
    d = np.array([dx, dy]) / math.hypot(dx, dy)
    n = np.array([-d[1], d[0]])
    back = tip - 1.6 * size * d
    draw.polygon([tuple(tip), tuple(back + 0.7 * size * n), tuple(back - 0.7 * size * n)], fill=rgb255(OPPONENT),
                 outline=(0, 0, 0))  # fmt: skip
    label = "opponent"
    lw = draw.textlength(label, font=_font(size - 2))
    lx = float(np.clip(back[0] - 0.5 * lw - 1.2 * size * d[0], PAD, w - lw - PAD))
    ly = float(np.clip(back[1] - 0.5 * size - 1.2 * size * d[1], scene_top + PAD, scene_top + h - size - PAD))
    draw.text((lx, ly), label, font=_font(size - 2), fill=rgb255(OPPONENT), stroke_width=2, stroke_fill=(0, 0, 0))


def annotate(scene: np.ndarray, layout: Layout, caption: Caption, frame_index: int, crash: str | None,
             text: FrameText | None = None) -> np.ndarray:  # fmt: skip
    """The scene with a band above (title, outcome; from the crash on magenta, `crash` replacing the outcome)
    and a band below (legend; status line and time), an arrow to an opponent outside the picture and, from the
    crash on, a magenta border round the whole frame."""
    from PIL import Image, ImageDraw

    text = text or FrameText()
    w, h, top, size = layout.width, layout.scene_height, layout.band, layout.size
    if scene.shape[:2] != (h, w):
        raise ValueError(f"scene is {scene.shape[1]}x{scene.shape[0]} px, the layout's {w}x{h}")
    font, small = _font(size), _font(max(9, size - 2))
    image = Image.new("RGB", (w, layout.height), (0, 0, 0))
    image.paste(Image.fromarray(scene), (0, top))
    draw = ImageDraw.Draw(image, "RGBA")
    if crash is not None:
        draw.rectangle((0, 0, w, top), fill=rgb255(CRASH))
    draw.text((PAD + 2, PAD), caption.title, font=font, fill=(255, 255, 255))
    second = caption.outcome if crash is None else crash
    draw.text((PAD + 2, PAD + size + PAD), second, font=font, fill=(255, 230, 120) if crash is None else (255,) * 3)
    if text.pointer is not None:
        _pointer(draw, top, w, h, text.pointer, size)
    y = top + h + PAD - 1
    _legend(draw, y, w, max(9, size - 2))
    stamp = f"t = {frame_index / 10:.1f} s  (frame {frame_index})"
    tw = draw.textlength(stamp, font=small)
    y2 = y + size + PAD - 1  # the second line ends above the crash border
    draw.text((w - tw - 2 * PAD, y2), stamp, font=small, fill=(255, 255, 255))
    draw.text((PAD + 2, y2), text.status, font=small, fill=(255, 230, 120))
    if crash is not None:
        draw.rectangle((0, 0, w - 1, layout.height - 1), outline=rgb255(CRASH), width=BORDER)
    return np.asarray(image)


def side_by_side(left: np.ndarray, right: np.ndarray, gap: int = 4) -> np.ndarray:
    """Two panels of equal size next to each other, a dark gap between them (the width stays even)."""
    h = left.shape[0]
    spacer = np.full((h, gap, 3), 16, np.uint8)
    return np.concatenate([left, spacer, right], axis=1)

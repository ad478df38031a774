"""Write frames as an H.264 mp4 (imageio-ffmpeg's bundled ffmpeg) or, as a fallback, a gif (imageio + Pillow).

Files are written to a temporary sibling and renamed into place, so an interrupted render leaves no half video.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from catbench.io import atomic_path

VIDEO_SUFFIXES = (".mp4", ".gif")


def _mp4(frames: Iterable[np.ndarray], path: str, fps: int, size: tuple[int, int]) -> None:
    import imageio_ffmpeg

    writer = imageio_ffmpeg.write_frames(
        path, size, fps=fps, codec="libx264", pix_fmt_out="yuv420p", quality=7, macro_block_size=2,
        output_params=["-movflags", "+faststart"], ffmpeg_log_level="error",
    )  # fmt: skip
    writer.send(None)
    try:
        for frame in frames:
            writer.send(np.ascontiguousarray(frame))
    finally:
        writer.close()


def _gif(frames: Iterable[np.ndarray], path: str, fps: int) -> None:
    import imageio.v3 as iio

    iio.imwrite(path, np.stack(list(frames)), extension=".gif", duration=1000.0 / fps, loop=0)


def mp4_available() -> str | None:
    """None when mp4s can be written, else why not (what to install)."""
    try:
        import imageio_ffmpeg

        imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError) as err:
        return f"imageio-ffmpeg is not usable ({err}); pip install imageio-ffmpeg"
    return None


def write_video(frames: list[np.ndarray], path: str | Path, fps: int) -> Path:
    """Write `frames` ([H, W, 3] uint8, all one size) to `path` (.mp4 or .gif) atomically; an mp4 that cannot
    be encoded here (no imageio-ffmpeg) becomes a gif beside it, with a warning. Returns the path written."""
    path = Path(path)
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise ValueError(f"{path}: the video must end in {' or '.join(VIDEO_SUFFIXES)}")
    if not frames:
        raise ValueError(f"{path}: no frames to write")
    if path.suffix.lower() == ".mp4":
        why = mp4_available()
        if why is not None:
            path = path.with_suffix(".gif")
            print(f"warning: {why}; writing {path} instead", file=sys.stderr)
    with atomic_path(path) as tmp:
        if path.suffix.lower() == ".mp4":
            h, w = frames[0].shape[:2]
            _mp4(frames, str(tmp), fps, (w, h))
        else:
            _gif(frames, str(tmp), fps)
    return path

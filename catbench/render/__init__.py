"""Offscreen rendering of episodes (`python -m catbench render`, `bench generation --videos N`).

The package imports nothing heavy: `catbench.sim.gl_backend` must be usable before mujoco is imported, because
MuJoCo reads `MUJOCO_GL` at import. The rendering API is reached through these lazily imported names:
`EpisodeSpec`, `RenderConfig`, `render_episode` (one episode, or a logged/generated pair side by side) and
`render_results` (the first N episodes of a results folder). Where the camera stands each frame is
`catbench.render.camera` (plain geometry, no MuJoCo); what is drawn besides the boxes, `catbench.render.marks`;
the captions, `catbench.render.overlay`.
"""

from __future__ import annotations

from typing import Any

_LAZY = {
    "EpisodeSpec": "catbench.render.episode",
    "RenderResult": "catbench.render.episode",
    "render_episode": "catbench.render.episode",
    "RenderConfig": "catbench.sim.frames",
    "render_results": "catbench.render.results",
}

__all__ = sorted(_LAZY)


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'catbench.render' has no attribute {name!r}")
    import importlib

    return getattr(importlib.import_module(module), name)

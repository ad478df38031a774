"""Which OpenGL backend MuJoCo renders offscreen with, chosen before `mujoco` is imported.

MuJoCo reads `MUJOCO_GL` once, when `mujoco` is imported, and defaults to GLFW, which needs a display. So a
process that renders must settle `MUJOCO_GL` first: a user's own value is used as it is, once a tiny offscreen
context opens with it (otherwise the process stops with what to install, before any episode is simulated);
without one, `egl` and then `osmesa` are tried. Each try runs in a subprocess (a failing GL library can abort the
process that loads it). This module never imports mujoco itself.
"""

from __future__ import annotations

import os
import subprocess
import sys

GL_ENV = "MUJOCO_GL"
CANDIDATES = ("egl", "osmesa")
SOFTWARE_RENDERERS = ("llvmpipe", "softpipe", "swrast", "software")
"""Substrings of GL_RENDERER that mean a CPU rasteriser (shadows are turned off there)."""

INSTALL_HINT = (
    "install one of: Mesa's EGL (Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri) or OSMesa "
    "(apt-get install libosmesa6), or set MUJOCO_GL to a backend that works here (egl, osmesa, glfw with a display)"
)

BACKEND_HINTS = {
    "egl": "Debian/Ubuntu: apt-get install libegl1 libgl1-mesa-dri, or use MUJOCO_GL=osmesa",
    "osmesa": "Debian/Ubuntu: apt-get install libosmesa6, or use MUJOCO_GL=egl",
    "glfw": "GLFW needs a display (DISPLAY); without one use MUJOCO_GL=egl or MUJOCO_GL=osmesa",
}
"""What to do when the backend a user set cannot open a context."""

_PROBE = (
    "import mujoco\n"
    "ctx = mujoco.GLContext(64, 64)\n"
    "ctx.make_current()\n"
    "ctx.free()\n"
)


class RenderBackendError(RuntimeError):
    """No OpenGL backend can render offscreen in this process."""


def probe(backend: str, timeout: float = 60.0) -> str | None:
    """None if `backend` creates an offscreen context in a fresh interpreter, else the reason it did not."""
    env = {**os.environ, GL_ENV: backend}
    if backend == "egl":
        env.setdefault("PYOPENGL_PLATFORM", "egl")
    elif backend == "osmesa":
        env["PYOPENGL_PLATFORM"] = "osmesa"
    try:
        done = subprocess.run(
            [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=timeout
        )
    except subprocess.TimeoutExpired:
        return f"timed out after {timeout:.0f} s"
    if done.returncode == 0:
        return None
    lines = [line for line in done.stderr.strip().splitlines() if line.strip()]
    return lines[-1] if lines else f"exit status {done.returncode}"


def configure(candidates: tuple[str, ...] = CANDIDATES) -> str:
    """Set `MUJOCO_GL` for this process (a value already set is kept, once it opens a context) and return it.

    Raises `RenderBackendError` naming what to install when the value set cannot open a context, when no
    candidate works, and when mujoco was imported before a value was chosen (too late to change it)."""
    chosen = os.environ.get(GL_ENV, "").strip().lower()
    if chosen:
        reason = probe(chosen)
        if reason is not None:
            known = ", ".join(BACKEND_HINTS)
            hint = BACKEND_HINTS.get(chosen, f"{GL_ENV} must name a backend that works here: {known}")
            raise RenderBackendError(f"{GL_ENV}={chosen} cannot open an offscreen OpenGL context ({reason}); {hint}")
        return chosen
    if "mujoco" in sys.modules:
        raise RenderBackendError(
            f"mujoco was imported before {GL_ENV} was set, so it renders through GLFW (needs a display); "
            f"set {GL_ENV}=egl or {GL_ENV}=osmesa before starting Python"
        )
    reasons = []
    for backend in candidates:
        reason = probe(backend)
        if reason is None:
            os.environ[GL_ENV] = backend
            if backend == "osmesa":
                os.environ["PYOPENGL_PLATFORM"] = "osmesa"
            return backend
        reasons.append(f"{backend}: {reason}")
    raise RenderBackendError(f"no offscreen OpenGL backend works ({'; '.join(reasons)}); {INSTALL_HINT}")


def active() -> str:
    """The backend the imported mujoco renders with ("egl", "osmesa", "glfw", ...); imports mujoco."""
    import mujoco

    module = getattr(getattr(mujoco, "GLContext", None), "__module__", "") or ""
    for name in ("egl", "osmesa", "glfw", "cgl", "wgl"):
        if module.endswith(f".{name}") or module.endswith(f".{name}.__init__"):
            return name
    return os.environ.get(GL_ENV, "glfw").strip().lower() or "glfw"


def is_software(gl_renderer: str) -> bool:
    """Whether a GL_RENDERER string names a CPU rasteriser (Mesa llvmpipe / softpipe, OSMesa)."""
    text = gl_renderer.lower()
    return any(s in text for s in SOFTWARE_RENDERERS)

"""Frames of an episode, rendered offscreen by MuJoCo from the MjModel / MjData the episode runs on.

The simulator's compiled model is shared through a cache and never mutated, so the renderer works on a copy
that differs only in visual settings (offscreen framebuffer size, orthographic projection, far plane); the
MjData is the simulator's own, read after every step, so a frame shows exactly the poses that were collided.

Colours are set per frame in the `mjvScene` (not in the model): the ego red, the episode's opponent orange,
other vehicles blue, pedestrians and cyclists green, the agent the ego crashed into magenta from the crash
on. Agents the compiler left out of the collision model (they can never reach the ego) are drawn as pale
boxes from the episode's tracks, so the picture shows the whole traffic. The crash spot gets a magenta disc.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from catbench.scenario.types import AgentType, Scenario
from catbench.sim.compiler import GEOM_EGO, GROUP_AGENT, GROUP_CURB, GROUP_EGO, GROUP_VISUAL, CompiledScene
from catbench.sim.gl_backend import RenderBackendError, active, is_software
from catbench.sim.simulation import Simulation

CAMERAS = ("topdown", "chase")
FOVY = 45.0
"""Vertical field of view (degrees) of both cameras."""

EGO_RGBA = (0.92, 0.12, 0.10, 1.0)
OPPONENT_RGBA = (1.0, 0.55, 0.0, 1.0)
VEHICLE_RGBA = (0.20, 0.42, 0.92, 1.0)
VRU_RGBA = (0.15, 0.78, 0.30, 1.0)
OUTSIDE_RGBA = (0.62, 0.68, 0.80, 1.0)
CRASH_RGBA = (0.95, 0.10, 0.95, 1.0)
"""Magenta: the crash partner from the crash frame on, the disc at the crash spot and the crash frame's border."""


@dataclass(frozen=True)
class RenderConfig:
    """How frames look.

    Attributes:
      width, height: pixels of one panel (even numbers: H.264 with yuv420p needs them).
      camera: "topdown" (fixed orthographic view of the whole episode, its long side horizontal) or "chase"
        (behind and above the ego, following it).
      fps: video frame rate; 10 plays the 10 Hz episode in real time.
      hold_s: seconds the last frame is held, so that a crash stays on screen.
      shadows: None turns shadows and reflections off on software renderers (llvmpipe, OSMesa) only.
      margin: metres of map around the episode in the top-down view.
      chase_distance, chase_elevation: the chase camera's distance (m) and elevation (degrees, negative: above).
      samples: multisamples of the offscreen buffer; 0 renders about 3x faster on llvmpipe, but lane lines
        (0.15 m, under a pixel in a scene-wide view) break into dashes.
    """

    width: int = 640
    height: int = 480
    camera: str = "topdown"
    fps: int = 10
    hold_s: float = 1.0
    shadows: bool | None = None
    margin: float = 12.0
    chase_distance: float = 24.0
    chase_elevation: float = -30.0
    samples: int = 4

    def validate(self) -> RenderConfig:
        if self.camera not in CAMERAS:
            raise ValueError(f"camera must be one of {CAMERAS}, got {self.camera!r}")
        for name in ("width", "height"):
            value = getattr(self, name)
            if value < 64 or value > 4096 or value % 2:
                raise ValueError(f"{name} must be an even number of pixels in [64, 4096], got {value}")
        if self.samples not in (0, 1, 2, 4, 8):
            raise ValueError(f"samples must be 0, 1, 2, 4 or 8, got {self.samples}")
        if not 1 <= self.fps <= 60:
            raise ValueError(f"fps must be in [1, 60], got {self.fps}")
        if not (self.hold_s >= 0 and math.isfinite(self.hold_s)):
            raise ValueError(f"hold_s must be >= 0, got {self.hold_s}")
        return self


@dataclass(frozen=True)
class TopDownView:
    """A fixed top-down framing: centre (m), azimuth (degrees) and the vertical extent shown (m)."""

    center: tuple[float, float]
    azimuth: float
    extent: float


def frame_view(points: np.ndarray, config: RenderConfig) -> TopDownView:
    """The top-down framing of [P, 2] points: the long side of their spread along the image's width, all of
    them inside the frame with `margin` metres around (long straight scenes fill the frame, not a thin strip)."""
    pts = np.asarray(points, np.float64)
    pts = pts[np.isfinite(pts).all(axis=1)]
    if len(pts) == 0:
        raise ValueError("no finite points to frame")
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    spread = pts - centre
    _, _, vt = np.linalg.svd(spread, full_matrices=False) if len(pts) > 1 else (None, None, np.eye(2))
    long_axis = vt[0] if vt.shape[0] > 0 else np.array([1.0, 0.0])
    theta = math.atan2(long_axis[1], long_axis[0])
    u = spread @ np.array([math.cos(theta), math.sin(theta)])
    v = spread @ np.array([-math.sin(theta), math.cos(theta)])
    mid_u, mid_v = 0.5 * (u.max() + u.min()), 0.5 * (v.max() + v.min())
    centre = centre + mid_u * np.array([math.cos(theta), math.sin(theta)]) + mid_v * np.array(
        [-math.sin(theta), math.cos(theta)]
    )
    half_u = 0.5 * (u.max() - u.min()) + config.margin
    half_v = 0.5 * (v.max() - v.min()) + config.margin
    aspect = config.width / config.height
    extent = 2.0 * max(half_v, half_u / aspect)
    # The image's up direction is the camera's azimuth; the long axis must run left to right.
    return TopDownView((float(centre[0]), float(centre[1])), math.degrees(theta) + 90.0, float(extent))


class SceneRenderer:
    """Offscreen renderer of one compiled scene; `frame(sim, ...)` draws the simulator's current state.

    Close it (or use it as a context manager): the GL context and its buffers are freed explicitly.
    """

    def __init__(self, scene: CompiledScene, scenario: Scenario, config: RenderConfig, view: TopDownView | None):
        backend = active()
        if backend not in ("egl", "osmesa"):
            import os

            if backend == "glfw" and not os.environ.get("DISPLAY"):
                raise RenderBackendError(
                    "mujoco renders through GLFW here and there is no display; start Python with MUJOCO_GL=egl or "
                    "MUJOCO_GL=osmesa (python -m catbench render chooses one itself)"
                )
        self.config, self.scene, self.scenario, self.view = config, scene, scenario, view
        model = copy.copy(scene.model)
        vis = model.vis
        vis.global_.offwidth = max(int(vis.global_.offwidth), config.width)
        vis.global_.offheight = max(int(vis.global_.offheight), config.height)
        vis.quality.offsamples = config.samples
        # Near and far planes are in units of the model's extent; a top-down camera stands `_distance` up.
        extent = max(float(model.stat.extent), 1e-3)
        self._distance = 0.5 * view.extent / math.tan(math.radians(0.5 * FOVY)) if view is not None else 0.0
        vis.global_.fovy = FOVY
        vis.map.znear = 0.1 / extent
        vis.map.zfar = (self._distance + 500.0) / extent
        # A headlight along the view lights the boxes' tops evenly (the scene's own light is a spot far above).
        vis.headlight.ambient[:] = (0.35, 0.35, 0.35)
        vis.headlight.diffuse[:] = (0.6, 0.6, 0.6)
        vis.headlight.specular[:] = (0.0, 0.0, 0.0)
        if config.camera == "topdown" and view is None:
            raise ValueError("the top-down camera needs a view")
        self.model = model
        self.renderer = mujoco.Renderer(model, config.height, config.width, max_geom=20000)
        from OpenGL import GL

        raw = GL.glGetString(GL.GL_RENDERER)  # the renderer's context is current after its construction
        self.gl_renderer = raw.decode() if isinstance(raw, bytes) else str(raw or "unknown")
        self.backend = backend
        shadows = config.shadows if config.shadows is not None else not is_software(self.gl_renderer)
        self._flags = {mujoco.mjtRndFlag.mjRND_SHADOW: shadows, mujoco.mjtRndFlag.mjRND_REFLECTION: shadows}
        self.option = mujoco.MjvOption()
        for group in (GROUP_CURB, GROUP_AGENT, GROUP_VISUAL, GROUP_EGO):
            self.option.geomgroup[group] = 1
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self._base_rgba = self._geom_colours()
        self._outside = np.setdiff1d(
            np.flatnonzero(np.arange(scenario.n_agents) != scenario.sdc), scene.agents, assume_unique=True
        )

    def _geom_colours(self) -> dict[int, tuple[float, ...]]:
        """Colour per agent / ego geom id (map geoms keep the model's colours)."""
        out: dict[int, tuple[float, ...]] = {}
        vru = (int(AgentType.PEDESTRIAN), int(AgentType.CYCLIST))
        for g, code in enumerate(self.scene.geom_agent):
            if code == GEOM_EGO:
                out[g] = EGO_RGBA
            elif code >= 0:
                out[g] = VRU_RGBA if int(self.scenario.agent_type[code]) in vru else VEHICLE_RGBA
        return out

    def _place_camera(self, sim: Simulation) -> None:
        cam = self.camera
        if self.config.camera == "topdown":
            view = self.view
            cam.lookat[:] = (view.center[0], view.center[1], 0.0)
            cam.azimuth, cam.elevation, cam.distance = view.azimuth, -90.0, self._distance
            cam.orthographic = 1  # MuJoCo's orthographic view spans 2 * distance * tan(fovy / 2) vertically
        else:
            ego = sim.ego
            ahead = 6.0
            cam.lookat[:] = (ego.x + ahead * math.cos(ego.yaw), ego.y + ahead * math.sin(ego.yaw), 0.5)
            cam.azimuth = math.degrees(ego.yaw)
            cam.elevation, cam.distance = self.config.chase_elevation, self.config.chase_distance

    def frame(
        self, sim: Simulation, opponent: int, crashed: Sequence[int] = (), crash_xy: tuple[float, float] | None = None
    ) -> np.ndarray:
        """[H, W, 3] uint8: the simulator's current state; `crashed` agents magenta, a disc at `crash_xy`."""
        self._place_camera(sim)
        r = self.renderer
        r.update_scene(sim.data, camera=self.camera, scene_option=self.option)
        scn = r.scene
        for flag, on in self._flags.items():
            scn.flags[flag] = on
        geom_agent = self.scene.geom_agent
        crashed_set = {int(a) for a in crashed}
        for i in range(scn.ngeom):
            g = scn.geoms[i]
            if g.objtype != mujoco.mjtObj.mjOBJ_GEOM:
                continue
            rgba = self._base_rgba.get(int(g.objid))
            if rgba is None:
                continue
            code = int(geom_agent[g.objid])
            if code in crashed_set:
                rgba = CRASH_RGBA
            elif code == opponent:
                rgba = OPPONENT_RGBA
            g.rgba[:] = rgba
        self._add_outside_agents(sim)
        if crash_xy is not None:
            # A flat disc (cylinder size: radius, half-height) under the boxes, so the two cars stay visible.
            self._add_geom(mujoco.mjtGeom.mjGEOM_CYLINDER, (3.0, 0.02, 0.0), (*crash_xy, 0.03), 0.0,
                           (CRASH_RGBA[0], CRASH_RGBA[1], CRASH_RGBA[2], 0.5))  # fmt: skip
        return r.render()

    def _add_geom(self, kind, size, pos, yaw: float, rgba) -> None:
        scn = self.renderer.scene
        if scn.ngeom >= scn.maxgeom:
            return
        c, s = math.cos(yaw), math.sin(yaw)
        mat = np.array([c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0])
        mujoco.mjv_initGeom(scn.geoms[scn.ngeom], kind, np.asarray(size, np.float64), np.asarray(pos, np.float64),
                            mat, np.asarray(rgba, np.float32))  # fmt: skip
        scn.ngeom += 1

    def _add_outside_agents(self, sim: Simulation) -> None:
        """Pale boxes for the agents valid at this frame that are not in the collision model."""
        tracks, f, s = sim.tracks, sim.frame, self.scenario
        for a in self._outside:
            if not tracks.valid[a, f]:
                continue
            size = (0.5 * float(s.length[a]), 0.5 * float(s.width[a]), 0.5 * float(s.height[a]))
            pos = (float(tracks.x[a, f]), float(tracks.y[a, f]), size[2])
            self._add_geom(mujoco.mjtGeom.mjGEOM_BOX, size, pos, float(tracks.yaw[a, f]), OUTSIDE_RGBA)

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


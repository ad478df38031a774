"""Frames of an episode, rendered offscreen by MuJoCo from the MjModel / MjData the episode runs on.

The simulator's compiled model is shared through a cache and never mutated, so the renderer works on a copy
that differs only in visual settings (offscreen framebuffer size, orthographic projection, far plane); the
MjData is the simulator's own, read after every step, so a frame shows exactly the poses that were collided.

Colours (`catbench.sim.colors`, shared with the scene plots) are set per frame in the `mjvScene` (not in the
model): the ego red, the episode's opponent orange, other vehicles blue, pedestrians and cyclists green, the
agent the ego crashed into magenta from the crash on. Agents the compiler left out of the collision model (they
can never reach the ego) are drawn as pale boxes from the episode's tracks, so the picture shows the whole
traffic. A caller places the camera per frame (`CameraPose`) and adds its own marks (`frame(decorate=...)`,
`add_geom`): `catbench.render` draws trails, plans and the crash mark that way.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import mujoco
import numpy as np

from catbench.scenario.types import AgentType, Scenario
from catbench.sim.colors import CRASH, EGO, OPPONENT, OUTSIDE, VEHICLE, VRU
from catbench.sim.compiler import GEOM_EGO, GROUP_AGENT, GROUP_CURB, GROUP_EGO, CompiledScene
from catbench.sim.gl_backend import RenderBackendError, active, is_software
from catbench.sim.simulation import Simulation
from catbench.sim.visuals import GROUP_VISUAL

CAMERAS = ("topdown", "chase", "overview")
FOVY = 45.0
"""Vertical field of view (degrees) of every camera."""
ZFAR = 2000.0
"""Far plane (m): beyond the farthest camera distance any view uses."""


@dataclass(frozen=True)
class RenderConfig:
    """How frames look.

    Attributes:
      width, height: pixels of one panel (even numbers: H.264 with yuv420p needs them).
      camera: "topdown" (orthographic, following the ego and the opponent: both in the frame, each car at
        least `min_car_px` long), "chase" (behind and above the ego, turned as far as needed to keep the
        opponent in view: it looks back at an opponent coming from behind) or "overview" (fixed orthographic view
        of the whole episode, its long side horizontal); see `catbench.render.camera`.
      fps: video frame rate; 10 plays the 10 Hz episode in real time.
      hold_s: seconds the last frame is held, so that a crash stays on screen.
      shadows: None turns shadows and reflections off on software renderers (llvmpipe, OSMesa) only.
      margin: metres of map around the ego and the opponent (topdown), around the whole episode (overview).
      min_car_px: the top-down camera never zooms out so far that the ego or a vehicle opponent is shorter
        than this (pixels); an opponent that does not fit then gets an arrow at the frame's edge.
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
    min_car_px: float = 40.0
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
        if not (self.min_car_px > 0 and math.isfinite(self.min_car_px)):
            raise ValueError(f"min_car_px must be > 0, got {self.min_car_px}")
        return self


@dataclass(frozen=True)
class CameraPose:
    """MuJoCo's free camera: it stands `distance` from `lookat` (m) along azimuth / elevation (degrees, negative
    elevation: above), looking at it; orthographic views span 2 * distance * tan(FOVY / 2) vertically."""

    lookat: tuple[float, float, float]
    azimuth: float
    elevation: float
    distance: float
    orthographic: bool = False


@dataclass(frozen=True)
class TopDownView:
    """A fixed top-down framing: centre (m), azimuth (degrees) and the vertical extent shown (m)."""

    center: tuple[float, float]
    azimuth: float
    extent: float

    def pose(self) -> CameraPose:
        """The orthographic camera straight above `center`; the image's up is the azimuth."""
        distance = 0.5 * self.extent / math.tan(math.radians(0.5 * FOVY))
        return CameraPose((self.center[0], self.center[1], 0.0), self.azimuth, -90.0, distance, True)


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
    """Offscreen renderer of one compiled scene; `frame(sim, ...)` draws the simulator's current state, seen from
    the pose it is given or else from the fixed top-down `view`.

    Close it (or use it as a context manager): the GL context and its buffers are freed explicitly.
    """

    def __init__(self, scene: CompiledScene, scenario: Scenario, config: RenderConfig, view: TopDownView | None = None):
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
        # Near and far planes are in units of the model's extent.
        extent = max(float(model.stat.extent), 1e-3)
        vis.global_.fovy = FOVY
        vis.map.znear = 0.1 / extent
        vis.map.zfar = ZFAR / extent
        # A headlight along the view lights the boxes' tops evenly (the scene's own light is a spot far above).
        vis.headlight.ambient[:] = (0.35, 0.35, 0.35)
        vis.headlight.diffuse[:] = (0.6, 0.6, 0.6)
        vis.headlight.specular[:] = (0.0, 0.0, 0.0)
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
                out[g] = EGO
            elif code >= 0:
                out[g] = VRU if int(self.scenario.agent_type[code]) in vru else VEHICLE
        return out

    def _place_camera(self, pose: CameraPose) -> None:
        cam = self.camera
        cam.lookat[:] = pose.lookat
        cam.azimuth, cam.elevation, cam.distance = pose.azimuth, pose.elevation, pose.distance
        cam.orthographic = int(pose.orthographic)

    def frame(
        self,
        sim: Simulation,
        opponent: int,
        crashed: Sequence[int] = (),
        pose: CameraPose | None = None,
        decorate: Callable[[SceneRenderer], None] | None = None,
    ) -> np.ndarray:
        """[H, W, 3] uint8: the simulator's current state seen from `pose` (default: the fixed `view`), `crashed`
        agents magenta; `decorate(self)` adds geoms (`add_geom`, `add_connector`) before the frame is drawn."""
        if pose is None:
            if self.view is None:
                raise ValueError("a frame needs a camera pose or the renderer's fixed view")
            pose = self.view.pose()
        self._place_camera(pose)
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
                rgba = CRASH
            elif code == opponent:
                rgba = OPPONENT
            g.rgba[:] = rgba
        self._add_outside_agents(sim)
        if decorate is not None:
            decorate(self)
        return r.render()

    def add_geom(self, kind, size, pos, yaw: float, rgba) -> None:
        """One more geom in this frame's scene (dropped when the scene is full)."""
        scn = self.renderer.scene
        if scn.ngeom >= scn.maxgeom:
            return
        c, s = math.cos(yaw), math.sin(yaw)
        mat = np.array([c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0])
        mujoco.mjv_initGeom(scn.geoms[scn.ngeom], kind, np.asarray(size, np.float64), np.asarray(pos, np.float64),
                            mat, np.asarray(rgba, np.float32))  # fmt: skip
        scn.ngeom += 1

    def add_connector(self, kind, width: float, start, end, rgba) -> None:
        """A line (width in pixels), capsule or arrow (width in m) from `start` to `end` [3] in this frame's scene."""
        scn = self.renderer.scene
        if scn.ngeom >= scn.maxgeom:
            return
        g = scn.geoms[scn.ngeom]
        mujoco.mjv_initGeom(g, kind, np.zeros(3), np.zeros(3), np.eye(3).ravel(), np.asarray(rgba, np.float32))
        mujoco.mjv_connector(g, kind, width, np.asarray(start, np.float64), np.asarray(end, np.float64))
        scn.ngeom += 1

    def _add_outside_agents(self, sim: Simulation) -> None:
        """Pale boxes for the agents valid at this frame that are not in the collision model."""
        tracks, f, s = sim.tracks, sim.frame, self.scenario
        for a in self._outside:
            if not tracks.valid[a, f]:
                continue
            size = (0.5 * float(s.length[a]), 0.5 * float(s.width[a]), 0.5 * float(s.height[a]))
            pos = (float(tracks.x[a, f]), float(tracks.y[a, f]), size[2])
            self.add_geom(mujoco.mjtGeom.mjGEOM_BOX, size, pos, float(tracks.yaw[a, f]), OUTSIDE)

    def close(self) -> None:
        self.renderer.close()

    def __enter__(self) -> SceneRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


"""Render one episode (or a logged / generated pair side by side) to a video, reproducing it from its seeds.

An episode is named by an `EpisodeSpec`: scene, agent, generator and the benchmark's root seed. The traffic comes
from the rounds `catbench.bench.generation` runs (`catbench.bench.runner.attack_rounds`, the same seeds and
rounds: `cat5` drives four rounds into its ego buffer before the fifth plan), so `render --seed 0 --generator cat5`
shows the episode that `bench generation --seed 0` judged. The frames come from the simulator while it runs the episode.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from catbench.adversary.loop import SEED_LAYOUTS
from catbench.bench.generation import METHODS, MethodSpec
from catbench.constants import N_FRAMES
from catbench.episode import EpisodeRow
from catbench.render.camera import ChaseCamera, FollowCamera, OverviewCamera, Shot, travel_azimuth
from catbench.render.marks import Marks, agent_box, agent_speed, contact_point, ego_box
from catbench.render.overlay import Caption, FrameText, Layout, annotate, side_by_side
from catbench.scenario.bank import Bank
from catbench.scenario.types import AgentType, Scenario
from catbench.sim.frames import RenderConfig, SceneRenderer, frame_view

EPISODE_STEPS = N_FRAMES - 1
"""Decision steps of an episode that runs to its end (the progress bar's frames per episode)."""


@dataclass(frozen=True)
class EpisodeSpec:
    """Which episode to render.

    Attributes:
      scenario_id: the bank scenario.
      agent: the agent's registry name.
      generator: a benchmark method (`catbench.bench.generation.METHODS`: raw, cat1, cat5, ...) or a generator
        registry name (one round); None: the logged traffic.
      seed: the benchmark's root seed (`catbench.adversary.loop`).
      drive: changes to the env's default config, as `bench generation --env`.
      seeds: whose seeds rebuild the episode (`catbench.adversary.loop.SEED_LAYOUTS`): "generation" (`bench
        generation`) or "eval" (`eval`: the logged episode, or with generator "cat1" the safety-critical one, seeded
        by `catbench.adversary.loop.EvalSeeds`).
    """

    scenario_id: str
    agent: str
    generator: str | None = None
    seed: int = 0
    drive: Mapping[str, Any] = field(default_factory=dict)
    seeds: str = "generation"

    def method(self) -> MethodSpec | None:
        """The method whose rounds rebuild the traffic; None for the logged traffic."""
        if self.seeds not in SEED_LAYOUTS:
            raise ValueError(f"seeds must be one of {SEED_LAYOUTS}, got {self.seeds!r}")
        if self.generator is None:
            return None
        if self.seeds == "eval":
            if self.generator != "cat1":
                raise ValueError(f"eval episodes are logged (no generator) or cat1, got {self.generator!r}")
            return METHODS["cat1"]
        if self.generator in METHODS:
            return METHODS[self.generator]
        from catbench.adversary import GENERATORS

        if self.generator in GENERATORS:
            return MethodSpec(self.generator, self.generator, {}, 1, self.generator)
        raise ValueError(
            f"unknown generator {self.generator!r}; benchmark methods: {', '.join(METHODS)}; "
            f"generators: {', '.join(sorted(GENERATORS))}"
        )


@dataclass(frozen=True, eq=False)
class Traffic:
    """One episode to drive: its label, traffic override (None: the log), episode seed and opponent index."""

    label: str
    override: Any
    seed: int
    opponent: int


@dataclass(frozen=True, eq=False)
class Panel:
    """A rendered episode: its raw frames with their text and camera shots, its row, the agents it crashed into,
    and the GL that drew it."""

    traffic: Traffic
    frames: list[np.ndarray]
    texts: list[FrameText]
    shots: list[Shot]
    row: EpisodeRow
    crashed_agents: tuple[int, ...]
    backend: str
    gl_renderer: str


@dataclass(frozen=True)
class RenderResult:
    """What `render_episode` wrote and measured."""

    path: Path
    video_frames: int
    rows: tuple[EpisodeRow, ...]
    crash_video_frames: tuple[int, ...]
    backend: str
    gl_renderer: str
    render_s: float
    encode_s: float
    episode_frames: int

    @property
    def render_fps(self) -> float:
        return self.episode_frames / self.render_s if self.render_s > 0 else math.nan


def episode_traffic(env, agent, scenario: Scenario, spec: EpisodeSpec) -> tuple[Traffic, Traffic | None]:
    """(the logged episode, the generated one or None), with the seeds of the benchmark or the eval that judged it
    (`catbench.adversary.loop.SEED_LAYOUTS`; the rounds: `catbench.bench.runner.rebuild_rounds`)."""
    from catbench.adversary import get_generator
    from catbench.adversary.loop import layout_attack, layout_log_seed
    from catbench.bench.evaluate import EVAL_GENERATOR
    from catbench.bench.runner import rebuild_rounds

    sid = scenario.scenario_id
    method = spec.method()
    log_seed = layout_log_seed(spec.seeds, spec.seed, sid, spec.agent)
    logged = Traffic("logged", None, log_seed, int(scenario.adversary))
    if method is None:
        return logged, None
    name, options = EVAL_GENERATOR if spec.seeds == "eval" else (method.generator, method.options)
    attack = layout_attack(spec.seeds, spec.seed, sid, spec.agent, method.name, method.rounds)
    last = rebuild_rounds(env, agent, scenario, get_generator(name, **options), attack, log_seed)
    return logged, Traffic(method.name, last.traffic, last.seed, int(last.plan.opponent))


def load_agent(name: str):
    """A registered agent, or a policy file (`*.zip`, e.g. OUT/policy.zip of `train`) driven by TD3Agent."""
    if name.endswith(".zip"):
        from catbench.agents.rl import TD3Agent

        return TD3Agent(name)
    from catbench.agents import get_agent

    return get_agent(name)


def view_points(scenario: Scenario, traffics: list[Traffic]) -> np.ndarray:
    """The points the overview camera must show: the logged ego path and each episode's opponent path."""
    s = scenario
    pts = [np.stack([s.x[s.sdc][s.valid[s.sdc]], s.y[s.sdc][s.valid[s.sdc]]], axis=1)]
    for t in traffics:
        tracks = t.override.apply(s) if t.override is not None else None
        x, y, valid = (tracks.x, tracks.y, tracks.valid) if tracks is not None else (s.x, s.y, s.valid)
        pts.append(np.stack([x[t.opponent][valid[t.opponent]], y[t.opponent][valid[t.opponent]]], axis=1))
    return np.concatenate(pts).astype(np.float64)


def make_camera(config: RenderConfig, layout: Layout, scenario: Scenario, shown: list[Traffic]):
    """A fresh camera of `config.camera` for one panel (cameras follow their episode frame by frame)."""
    if config.camera == "chase":
        return ChaseCamera(layout.viewport, config.chase_distance, config.chase_elevation)
    if config.camera == "overview":
        scene = dataclasses.replace(config, height=layout.scene_height)
        return OverviewCamera(frame_view(view_points(scenario, shown), scene), layout.viewport)
    return FollowCamera(travel_azimuth(scenario), layout.viewport, config.margin, config.min_car_px)


def status_text(sim, scenario: Scenario, opponent: int, shot: Shot) -> str:
    """The speeds line: the ego's, the opponent's and how far apart their centres are, and the camera's note."""
    parts = [f"ego {sim.ego.speed:.1f} m/s"]
    box = agent_box(sim, scenario, opponent)
    if box is not None:
        speed = agent_speed(sim, opponent)
        gap = math.hypot(box.x - sim.ego.x, box.y - sim.ego.y)
        parts.append(f"opponent {'-' if speed is None else f'{speed:.1f}'} m/s, {gap:.0f} m away")
    else:
        parts.append("opponent not on the road")
    if shot.note:
        parts.append(shot.note)
    return "  |  ".join(parts)


class _FrameHook:
    """`run_episode`'s per-frame hook for `record`: opens the renderer after the reset (the simulator's scene is
    loaded then) and draws one frame per call from the panel's camera, with the marks and the first crash."""

    def __init__(self, env, scenario: Scenario, traffic: Traffic, config: RenderConfig, camera, layout: Layout,
                 stack: ExitStack, bar=None):  # fmt: skip
        self.env, self.scenario, self.traffic, self.config = env, scenario, traffic, config
        self.camera, self.layout, self.stack, self.bar = camera, layout, stack, bar
        self.marks = Marks(scenario, traffic.opponent)
        self.renderer: SceneRenderer | None = None
        self.frames: list[np.ndarray] = []
        self.texts: list[FrameText] = []
        self.shots: list[Shot] = []
        self.crash_xy: tuple[float, float] | None = None

    def __call__(self, info: dict[str, Any]) -> None:
        sim = self.env.sim
        crashed: tuple[int, ...] = ()
        if self.renderer is None:
            scene_config = dataclasses.replace(self.config, height=self.layout.scene_height)
            self.renderer = self.stack.enter_context(SceneRenderer(sim.scene, self.scenario, scene_config))
        else:
            crashed = tuple(info["crashed_agents"])
            if crashed and self.crash_xy is None:
                self.crash_xy = contact_point(sim, crashed[0])
            if self.bar is not None:
                self.bar.update(1)
        s, opp = self.scenario, self.traffic.opponent
        is_car = int(s.agent_type[opp]) == int(AgentType.VEHICLE)
        shot = self.camera.shot(ego_box(sim, s), agent_box(sim, s, opp), is_car)
        crash_xy = self.crash_xy
        self.frames.append(self.renderer.frame(sim, opp, crashed, shot.pose,
                                               lambda r: self.marks.draw(r, sim, crash_xy)))  # fmt: skip
        self.texts.append(FrameText(status_text(sim, s, opp, shot), shot.pointer))
        self.shots.append(shot)


def record(env, agent, scenario: Scenario, traffic: Traffic, config: RenderConfig, camera, layout: Layout,
           bar=None) -> Panel:  # fmt: skip
    """Drive the episode once (`catbench.bench.runner.run_episode`), rendering the simulator's state after the
    reset and after every step."""
    from catbench.bench.runner import run_episode

    with ExitStack() as stack:
        hook = _FrameHook(env, scenario, traffic, config, camera, layout, stack, bar)
        episode = run_episode(env, agent, scenario.scenario_id, traffic.seed, traffic.override, hook)
        backend, gl = hook.renderer.backend, hook.renderer.gl_renderer
    if bar is not None:
        _finish_bar(bar, episode.row)
    return Panel(traffic, hook.frames, hook.texts, hook.shots, episode.row, tuple(episode.info["crashed_agents"]),
                 backend, gl)  # fmt: skip


def _who(scenario: Scenario, agent: int, opponent: int) -> str:
    kind = AgentType(int(scenario.agent_type[agent])).name.lower()
    role = "the opponent" if agent == opponent else "not the opponent"
    return f"{kind} {scenario.track_id[agent]} ({role})"


def outcome_text(scenario: Scenario, panel: Panel) -> str:
    """One line: what happened, when, and the route completion."""
    row = panel.row
    if row.crashed:
        partner = _who(scenario, panel.crashed_agents[0], panel.traffic.opponent)
        what = f"crash at {row.first_crash_frame / 10:.1f} s with {partner}"
    elif row.out_of_road:
        what = f"left the road ({row.out_of_road_cause}) at {row.out_of_road_frame / 10:.1f} s"
    elif row.is_success:
        what = f"arrived at {row.frames / 10:.1f} s"
    else:
        what = "no crash"
    return f"outcome: {what}; route {100 * row.route_completion:.0f} %"


def annotated(scenario: Scenario, panel: Panel, title: str, n_frames: int, layout: Layout) -> list[np.ndarray]:
    """The panel's frames with captions, padded to `n_frames` by holding its last frame."""
    caption = Caption(title, outcome_text(scenario, panel))
    crash_at = panel.row.first_crash_frame if panel.row.crashed else -1
    crash_text = caption.outcome.replace("outcome: crash", "CRASH", 1) if crash_at >= 0 else None
    out = []
    for i in range(n_frames):
        f = min(i, len(panel.frames) - 1)
        crash = crash_text if 0 <= crash_at <= f else None
        out.append(annotate(panel.frames[f], layout, caption, f, crash, panel.texts[f]))
    return out


def render_episode(
    bank: Bank,
    spec: EpisodeSpec,
    out: str | Path,
    config: RenderConfig | None = None,
    side: bool = False,
    progress: bool = False,
) -> RenderResult:
    """Render the episode of `spec` to `out` (.mp4, or .gif); `side`: the logged episode on the left, the
    generated one on the right, both under one camera. Writes `out` with a `.json` sidecar (what, outcome,
    timings, provenance) beside it."""
    from catbench.bench.runner import one_torch_thread
    from catbench.env.drive import CATDriveEnv

    config = (config or RenderConfig()).validate()
    layout = Layout(config.width, config.height)
    if layout.scene_height < 64:
        raise ValueError(f"height {config.height} leaves no room for the scene under the captions; use 160 or more")
    method = spec.method()
    if side and method is None:
        raise ValueError("--side-by-side needs a generator: the logged scene is put next to the generated one")
    scenario = bank.load(spec.scenario_id)
    agent = load_agent(spec.agent)
    env = CATDriveEnv(bank, split=None, config=dict(spec.drive) or None, ego_control=agent.ego_control,
                      scenario_ids=[spec.scenario_id])  # fmt: skip
    try:
        with one_torch_thread():  # as the benchmark's workers: the same arithmetic, the same episodes
            logged, generated = episode_traffic(env, agent, scenario, spec)
            shown = [logged, generated] if side else [generated or logged]
            bar = _bar(progress, len(shown))
            start = time.perf_counter()
            panels = [record(env, agent, scenario, t, config, make_camera(config, layout, scenario, shown), layout,
                             bar) for t in shown]  # fmt: skip
            render_s = time.perf_counter() - start
        if bar is not None:
            bar.close()
    finally:
        env.close()
    return _write(bank, spec, scenario, panels, config, layout, Path(out), render_s)


def _finish_bar(bar, row) -> None:
    """Advance the bar over the frames an episode that ended early did not run, saying why: a bar left at 37/90
    reads as a failure."""
    left = EPISODE_STEPS - row.frames
    if left > 0:
        why = "crash" if row.crashed else "off road" if row.out_of_road else "arrived" if row.is_success else "ended"
        bar.set_postfix_str(f"episode ended at frame {row.frames} ({why})", refresh=False)
        bar.update(left)


def _bar(progress: bool, n_episodes: int):
    """A frame counter on a terminal only (`disable=None`: none in a log file)."""
    if not progress:
        return None
    from tqdm import tqdm

    return tqdm(total=EPISODE_STEPS * n_episodes, desc="render", unit="frame", disable=None)


def _titles(spec: EpisodeSpec, panels: list[Panel]) -> list[str]:
    head = f"{spec.scenario_id} | agent {spec.agent}"
    if len(panels) == 2:
        return [f"{head} | logged scene", f"{head} | generator {spec.generator}"]
    gen = spec.generator if spec.generator is not None else "none (logged traffic)"
    return [f"{head} | generator {gen} | seed {spec.seed}"]


def _write(bank, spec, scenario, panels: list[Panel], config: RenderConfig, layout: Layout, out: Path,
           render_s: float):  # fmt: skip
    from catbench.render.video import write_video

    n = max(len(p.frames) for p in panels) + int(round(config.hold_s * config.fps))
    columns = [annotated(scenario, p, t, n, layout) for p, t in zip(panels, _titles(spec, panels), strict=True)]
    frames = columns[0] if len(columns) == 1 else [side_by_side(a, b) for a, b in zip(*columns, strict=True)]
    start = time.perf_counter()
    path = write_video(frames, out, config.fps)
    encode_s = time.perf_counter() - start
    result = RenderResult(
        path=path,
        video_frames=len(frames),
        rows=tuple(p.row for p in panels),
        crash_video_frames=tuple(p.row.first_crash_frame if p.row.crashed else -1 for p in panels),
        backend=panels[0].backend,
        gl_renderer=panels[0].gl_renderer,
        render_s=render_s,
        encode_s=encode_s,
        episode_frames=sum(len(p.frames) for p in panels),
    )
    _sidecar(bank, spec, scenario, panels, config, result)
    return result


def camera_record(panel: Panel) -> dict[str, Any]:
    """How the panel's camera framed the episode: frames with the opponent wholly in the picture, and the shortest
    car length (px) of a top-down view."""
    px = [shot.car_px for shot in panel.shots if shot.car_px is not None]
    return {
        "frames": len(panel.shots),
        "opponent_in_view_frames": sum(shot.opponent_in_view for shot in panel.shots),
        "min_car_px": round(min(px), 1) if px else None,
    }


def _sidecar(bank, spec, scenario, panels, config, result: RenderResult) -> Path:
    import json

    from catbench import __version__
    from catbench.io import git_sha, write_atomic

    record = {
        "video": result.path.name,
        "episode": {**dataclasses.asdict(spec), "drive": dict(spec.drive)},
        "render": dataclasses.asdict(config),
        "panels": [
            {
                "label": p.traffic.label,
                "episode_seed": p.traffic.seed,
                "opponent": str(scenario.track_id[p.traffic.opponent]),
                "crash_video_frame": c,
                "camera": camera_record(p),
                "outcome": p.row.as_record(),
            }
            for p, c in zip(panels, result.crash_video_frames, strict=True)
        ],
        "video_frames": result.video_frames,
        "backend": result.backend,
        "gl_renderer": result.gl_renderer,
        "timing": {"render_s": result.render_s, "encode_s": result.encode_s, "render_fps": result.render_fps},
        "provenance": {"bank_sha256": bank.sha256, "seed": spec.seed, "catbench_version": __version__,
                       "git_sha": git_sha()},  # fmt: skip
    }
    path = result.path.with_suffix(".json")
    write_atomic(path, (json.dumps(record, indent=1) + "\n").encode())
    return path

"""Stage 2: scenes in MuJoCo.

- `route`: the ego's route (logged SDC path, resampled, extended) and route completion.
- `dynamics`: the ego's kinematic bicycle (`BicycleConfig`).
- `compiler`: Scenario -> MuJoCo model (curbs, agents, ego per substep slot, visual road markings), cached
  (`SceneCache`); `store` keeps compiled scenes on disk for later processes (`SceneStore`).
- `lidar`: the numpy agent lidar and the road-edge side sensor.
- `simulation`: `Simulation` (10 Hz decisions, 5 substeps, contacts each substep), `SimConfig`, `AgentTracks`.
- `frames`: offscreen frames of a simulated scene (`SceneRenderer`), below the env so that its `render_mode` can
  draw them; `gl_backend` picks MuJoCo's OpenGL backend before MuJoCo is imported (`catbench.render` uses both).
The box-overlap test and planar helpers are `catbench.geometry` (below every stage); hand-built scenes for tests
are `catbench.testing`; the timings behind the design are `catbench.bench.sim_design`.
"""

"""Stage 2: scenes in MuJoCo.

- `geometry`: the separating-axis box-overlap test (`boxes_overlap`) and planar helpers.
- `route`: the ego's route (logged SDC path, resampled, extended) and route completion.
- `dynamics`: the ego's kinematic bicycle (`BicycleConfig`).
- `compiler`: Scenario -> MuJoCo model (curbs, agents, ego, visual road markings), cached (`SceneCache`).
- `lidar`: the numpy agent lidar and the road-edge side sensor.
- `simulation`: `Simulation` (10 Hz decisions, 5 substeps, contacts each substep), `SimConfig`, `AgentTracks`.
- `handmade`: hand-built scenarios for tests and examples; `timing`: the measurements behind the design.
"""

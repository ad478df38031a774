"""Procedural synthetic scenario bank: five road layouts with IDM traffic, in the same datatypes as WOMD.

Why: every later stage (simulator, env, IDM and replay agents, traffic prior, adversary) must run and be tested on a
machine without the Waymo scenes, so the synthetic scenes imitate what those stages read from WOMD: lane centrelines
sampled every 0.5 m (as in the CAT scenes) with per-point half-widths, speed limits and entry / exit / neighbour
links, road lines, road edges that are open where roads join, crosswalks, stop signs and per-frame traffic-light
states; tracks at 10 Hz for 91 frames with masks that start late or end early, recentred on the SDC's frame-10
position after a random rigid motion of the whole scene (so offsets of 10^4 m and wrapped headings are exercised).

Layouts (`LAYOUTS`): a straight two-way road (2-3 lanes each way), a constant-radius curve (40-120 m), a signalised
4-way intersection (straight, left and right connector lanes; two-phase lights with permissive left turns), an
unsignalised T-junction (the stem yields; a stop sign), and a freeway on-ramp merge.

Traffic: every vehicle (and the occasional cyclist) follows a path of lanes (exit links through junctions) with an
IDM speed (desired speed = lane speed x U(0.7, 1.1), gap 2 m + 1.5 s headway, delta = 4) against its leader on the
path. Paths that share lanes see each other in one path coordinate (followers, merges), a vehicle slows for sharp
connector lanes ahead, stops at red lights, and yields at conflicting connector lanes (gap acceptance by priority,
and never into a connector another vehicle occupies). A logged box overlap is impossible by construction except in
rare dilemma cases; those vehicles are dropped and the traffic re-simulated, so logged traffic never overlaps.
Pedestrians walk on crosswalks (only where no vehicle comes near them) or on sidewalks outside the road edges.

The adversary is a vehicle other than the SDC whose path is designed to come near the SDC's (adjacent lane, crossing
or merging at the junction, the on-ramp); it is valid on all 91 frames, like the SDC, and comes within
`ADVERSARY_NEAR` metres of the SDC's logged positions (`adversary_rule = "objects_of_interest"`, as WOMD labels it).

Determinism: scene k of a bank draws only from `np.random.SeedSequence(seed).spawn(n)[k]`, so a bank is a pure
function of (n, seed) and its files are byte-identical across runs. Splits: a scene is in "test" when the first
8 bytes of sha256(scenario id), read as a fraction of 2^64, are below `test_fraction` (the rule the importer uses
for sources without their own split: stable, independent of n and of the order of scenes).
"""

from catbench.scenario.synth.assembly import (
    ADVERSARY_NEAR,
    LAYOUTS,
    build_synthetic_bank,
    generate_scenario,
    synthetic_scenarios,
)

__all__ = ["ADVERSARY_NEAR", "LAYOUTS", "build_synthetic_bank", "generate_scenario", "synthetic_scenarios"]

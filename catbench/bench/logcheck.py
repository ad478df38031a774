"""The exact box check on logged data: where does the logged SDC overlap another logged agent?

Replay crashes are matched against it scene by scene: a replayed ego can only crash where the log itself holds an
overlap. Poses are interpolated at the simulator's substeps (`catbench.sim.simulation.interpolate_tracks`, never
across an invalid frame) and tested with the separating-axis check; an overlap that is already there when the
agent (or the SDC) becomes valid is a spawn overlap, as in the simulator, and only a later fresh onset counts.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from catbench.geometry import boxes_overlap, make_boxes
from catbench.scenario.types import Scenario
from catbench.sim.simulation import interpolate_tracks


@dataclass(frozen=True)
class LoggedOverlap:
    """The SDC's box overlaps agent `agent` (scenario index, track id `track_id`) from `frame` on (the first
    substep of the onset, as a fractional frame)."""

    agent: int
    track_id: str
    frame: float
    agent_type: int
    length: float
    width: float


def logged_overlaps(scenario: Scenario, substeps: int = 5) -> list[LoggedOverlap]:
    """Every agent whose logged box the logged SDC box penetrates, excluding spawn overlaps; first onset each."""
    sdc = scenario.sdc
    xs, ys, yaws, ok = interpolate_tracks(scenario.x, scenario.y, scenario.yaw, scenario.valid, substeps)
    ego = make_boxes(xs[:, sdc], ys[:, sdc], yaws[:, sdc], scenario.length[sdc], scenario.width[sdc])
    boxes = make_boxes(xs, ys, yaws, scenario.length[None], scenario.width[None])
    both = ok & ok[:, [sdc]]
    overlap = boxes_overlap(ego[:, None], boxes) & both
    overlap[:, sdc] = False
    out = []
    for a in np.flatnonzero(overlap.any(axis=0)):
        # An onset counts when the pair was valid and apart at the previous substep.
        onset = overlap[1:, a] & both[:-1, a] & ~overlap[:-1, a]
        k = np.flatnonzero(onset)
        if len(k):
            out.append(
                LoggedOverlap(
                    int(a), str(scenario.track_id[a]), float(k[0] + 1) / substeps, int(scenario.agent_type[a]),
                    float(scenario.length[a]), float(scenario.width[a]),
                )
            )  # fmt: skip
    return out

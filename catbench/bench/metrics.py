"""Rollout metrics: small pure functions over per-episode rows (the paper's definitions, section 5 and app. C).

- route completion: mean over episodes of the completion at the episode's end;
- crash rate: fraction of episodes with a crash (a vehicle or a VRU: pedestrian, cyclist); a contact with a static
  object (cone, barrier) is an object crash, reported beside it (`crash_object_rate`) and never counted in it;
- out-of-road rate: fraction of episodes that left the road;
- success rate: fraction of episodes that arrived (completion >= 0.95).
Every rate of an empty list is NaN, never 0, so that a run with no episode cannot read as a perfect one.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields


@dataclass(frozen=True)
class EpisodeRow:
    """One episode of a rollout.

    Attributes:
      scenario_id: the bank scenario.
      crash_vehicle: the ego penetrated a vehicle's box.
      crash_vru: the ego penetrated a pedestrian's or cyclist's box.
      out_of_road: the ego hit a curb or strayed more than the lateral limit from the route.
      first_crash_frame: frame of the first crash (-1: none).
      crashed_with: track ids of the agents hit (static objects included), in first-contact order.
      route_completion: completion in [0, 1] at the episode's end.
      is_success: the ego arrived (completion >= 0.95).
      out_of_road_cause: "curb", "lateral" or "".
      out_of_road_frame: frame the ego left the road (-1: never).
      frames: decision steps the episode ran.
      spawn_overlaps: agents that appeared already overlapping the ego (not crashes).
      crash_object: the ego penetrated a static object's box (a cone, a barrier); not a crash.
      first_object_crash_frame: frame of the first object contact (-1: none).
    """

    scenario_id: str
    crash_vehicle: bool
    crash_vru: bool
    out_of_road: bool
    first_crash_frame: int
    crashed_with: tuple[str, ...]
    route_completion: float
    is_success: bool
    out_of_road_cause: str = ""
    out_of_road_frame: int = -1
    frames: int = 0
    spawn_overlaps: int = 0
    crash_object: bool = False
    first_object_crash_frame: int = -1

    @property
    def crashed(self) -> bool:
        return self.crash_vehicle or self.crash_vru

    @classmethod
    def from_info(cls, info: dict) -> EpisodeRow:
        """The row of an episode from the env's final `info`."""
        return cls(
            scenario_id=str(info["scenario_id"]),
            crash_vehicle=bool(info["crash_vehicle"]),
            crash_vru=bool(info["crash_vru"]),
            out_of_road=bool(info["out_of_road"]),
            first_crash_frame=int(info["first_crash_frame"]),
            crashed_with=tuple(str(t) for t in info["crashed_with"]),
            route_completion=float(info["route_completion"]),
            is_success=bool(info["is_success"]),
            out_of_road_cause=str(info.get("out_of_road_cause", "")),
            out_of_road_frame=int(info.get("out_of_road_frame", -1)),
            frames=int(info["frame"]),
            spawn_overlaps=int(info.get("spawn_overlaps", 0)),
            crash_object=bool(info.get("crash_object", False)),
            first_object_crash_frame=int(info.get("first_object_crash_frame", -1)),
        )

    def as_record(self) -> dict[str, object]:
        """A flat dict for CSV / JSON (`crashed_with` joined by ';')."""
        record = {f.name: getattr(self, f.name) for f in fields(self)}
        record["crashed_with"] = ";".join(self.crashed_with)
        return record


ROW_COLUMNS = tuple(f.name for f in fields(EpisodeRow))


def _mean(values: Sequence[float]) -> float:
    return float(sum(values) / len(values)) if values else math.nan


def route_completion(rows: Sequence[EpisodeRow]) -> float:
    return _mean([r.route_completion for r in rows])


def crash_rate(rows: Sequence[EpisodeRow]) -> float:
    return _mean([float(r.crashed) for r in rows])


def vehicle_crash_rate(rows: Sequence[EpisodeRow]) -> float:
    return _mean([float(r.crash_vehicle) for r in rows])


def vru_crash_rate(rows: Sequence[EpisodeRow]) -> float:
    return _mean([float(r.crash_vru) for r in rows])


def object_crash_rate(rows: Sequence[EpisodeRow]) -> float:
    return _mean([float(r.crash_object) for r in rows])


def out_of_road_rate(rows: Sequence[EpisodeRow]) -> float:
    return _mean([float(r.out_of_road) for r in rows])


def success_rate(rows: Sequence[EpisodeRow]) -> float:
    return _mean([float(r.is_success) for r in rows])


def summarize(rows: Sequence[EpisodeRow]) -> dict[str, float | int]:
    """The rollout summary: `episodes`, `route_completion`, `crash_rate`, `out_of_road_rate`, `success_rate`
    (means over episodes), the vehicle / VRU split of the crash rate, and the object crash rate beside it."""
    return {
        "episodes": len(rows),
        "route_completion": route_completion(rows),
        "crash_rate": crash_rate(rows),
        "out_of_road_rate": out_of_road_rate(rows),
        "success_rate": success_rate(rows),
        "crash_vehicle_rate": vehicle_crash_rate(rows),
        "crash_vru_rate": vru_crash_rate(rows),
        "crash_object_rate": object_crash_rate(rows),
    }

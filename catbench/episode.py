"""The episode record: one episode's outcome as the env's final `info` states it, typed once for every stage.

The one episode runner (`catbench.bench.runner.run_episode`) and training's episode log (`catbench.train.td3`)
make it with `EpisodeRow.from_info`; the benchmarks' rows carry its fields (`ROW_COLUMNS`) beside their own, and the
metrics (`catbench.bench.metrics`) are pure functions over sequences of it. It sits below every stage because
training, which may not import the benchmark, counts crashes too. pandas is an adapter only (`to_frame`,
`from_frame`); a row's flat form (`as_record`, `from_record`) is what the CSV files hold, `crashed_with` joined by ';'.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    import pandas as pd

OUT_OF_ROAD_CAUSES = ("", "curb", "lateral")


@dataclass(frozen=True)
class EpisodeRow:
    """One driven episode.

    Attributes:
      scenario_id: the bank scenario.
      crash_vehicle: the ego penetrated a vehicle's box.
      crash_vru: the ego penetrated a pedestrian's or cyclist's box.
      out_of_road: the ego hit a curb or strayed more than the lateral limit from the route.
      first_crash_frame: frame of the first vehicle or VRU crash (-1: none).
      crashed_with: track ids of the agents hit (static objects included), in first-contact order.
      route_completion: completion in [0, 1] at the episode's end.
      is_success: the ego arrived (completion >= 0.95) without a crash or leaving the road.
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
        """The paper's crash: a vehicle or a VRU (a static object is not one)."""
        return self.crash_vehicle or self.crash_vru

    def validate(self) -> EpisodeRow:
        """The row itself, or ValueError naming the first field that contradicts the env's definitions. A success
        beside a crash is not refused: committed rows of earlier env versions hold such (`catbench.env.drive`)."""
        problems = [
            ("route_completion", not (math.isfinite(self.route_completion) and 0.0 <= self.route_completion <= 1.0)),
            ("first_crash_frame", (self.first_crash_frame >= 0) != self.crashed or self.first_crash_frame < -1),
            ("first_object_crash_frame", (self.first_object_crash_frame >= 0) != self.crash_object
             or self.first_object_crash_frame < -1),
            ("out_of_road_cause", self.out_of_road_cause not in OUT_OF_ROAD_CAUSES),
            ("frames", self.frames < 0),
            ("spawn_overlaps", self.spawn_overlaps < 0),
        ]  # fmt: skip
        for name, bad in problems:
            if bad:
                raise ValueError(f"episode {self.scenario_id!r}: {name} = {getattr(self, name)!r} is inconsistent")
        return self

    @classmethod
    def from_info(cls, info: Mapping[str, Any]) -> EpisodeRow:
        """The row of an episode from the env's final `info` (validated)."""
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
        ).validate()

    def as_record(self) -> dict[str, object]:
        """A flat dict for CSV / JSON (`crashed_with` joined by ';'), in `ROW_COLUMNS` order."""
        record = {f.name: getattr(self, f.name) for f in fields(self)}
        record["crashed_with"] = ";".join(self.crashed_with)
        return record

    @classmethod
    def from_record(cls, record: Mapping[str, Any]) -> EpisodeRow:
        """The row of a flat record (`as_record`'s form, typed, e.g. a benchmark's row or a typed table's row);
        columns other than `ROW_COLUMNS` are ignored. Validated."""
        joined = record["crashed_with"]
        values = {k: record[k] for k in ROW_COLUMNS if k in record}
        values["crashed_with"] = tuple(str(joined).split(";")) if isinstance(joined, str) and joined else ()
        return cls(**{k: _TYPES[k](v) for k, v in values.items()}).validate()


ROW_COLUMNS = tuple(f.name for f in fields(EpisodeRow))
"""The record's fields in order: the flat columns every benchmark row carries."""
_TYPES = {"scenario_id": str, "crashed_with": tuple, "route_completion": float, "out_of_road_cause": str,
          **{k: bool for k in ("crash_vehicle", "crash_vru", "out_of_road", "is_success", "crash_object")},
          **{k: int for k in ("first_crash_frame", "out_of_road_frame", "frames", "spawn_overlaps",
                              "first_object_crash_frame")}}  # fmt: skip


def to_frame(rows: Iterable[EpisodeRow]) -> pd.DataFrame:
    """Rows as a DataFrame, one line each, columns `ROW_COLUMNS` (`crashed_with` joined by ';')."""
    import pandas as pd

    return pd.DataFrame([r.as_record() for r in rows], columns=list(ROW_COLUMNS))


def from_frame(frame: pd.DataFrame) -> tuple[EpisodeRow, ...]:
    """The rows of a typed table holding `ROW_COLUMNS` (other columns ignored), in order."""
    return tuple(EpisodeRow.from_record(r) for r in frame.to_dict("records"))


def from_records(records: Sequence[Mapping[str, Any]]) -> tuple[EpisodeRow, ...]:
    """The rows of flat records (a benchmark's episode rows), in order."""
    return tuple(EpisodeRow.from_record(r) for r in records)

"""The benchmark's metrics: small pure functions over sequences of episode records (the paper's definitions,
section 5 and app. C), used by `rollout`, `eval`, `bench generation`, `run` and the leaderboard.

- route completion: mean over episodes of the completion at the episode's end;
- crash rate: fraction of episodes with a crash (`EpisodeRow.crashed`: a vehicle or a VRU, pedestrian or cyclist);
  a contact with a static object (cone, barrier) is an object crash, reported beside it (`crash_object_rate`) and
  never counted in it;
- out-of-road rate: fraction of episodes that left the road;
- success rate: fraction of episodes that arrived (completion >= 0.95);
- attack success (`bench generation`'s attacks): the ego crashed at `FIRST_ATTACK_FRAME` or later, once the
  generated future had begun; its rate is over a generator's final episodes.
The functions read a row's fields by name, so a table's `itertuples()` serves where it holds them (the leaderboard's
entries hold route completion, the flags of `RATES` and the crash frame, not every record field). Every rate of an
empty list is NaN, never 0, so that a run with no episode cannot read as a perfect one. A rate over scenes carries
its Wilson 95 % interval (`rate_ci`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from catbench.bench.stats import rate, wilson_interval
from catbench.constants import CURRENT_INDEX
from catbench.episode import EpisodeRow

__all__ = ["FIRST_ATTACK_FRAME", "RATES", "attack_success", "attack_success_rate",
           "crash_rate", "flags", "object_crash_rate", "out_of_road_rate", "rate_ci", "route_completion",
           "success_rate", "summarize", "vehicle_crash_rate", "vru_crash_rate"]  # fmt: skip

FIRST_ATTACK_FRAME = CURRENT_INDEX + 1
"""A crash counts as an attack success from this frame on (frames 0..10 replay the logged history)."""


def attack_success(row: EpisodeRow) -> bool:
    """The benchmark's attack success: the ego crashed (vehicle or VRU) at `FIRST_ATTACK_FRAME` or later.

    `first_crash_frame` is that crash's frame (-1: none; `EpisodeRow.validate`), so it alone decides, and any row
    that holds it (a leaderboard entry's episode) is judged alike."""
    return bool(row.first_crash_frame >= FIRST_ATTACK_FRAME)


RATES = {"crash_rate": "crash", "out_of_road_rate": "out_of_road", "success_rate": "is_success"}
"""Table 2's binary rates and the per-episode flag each is the rate of, as `eval`'s rows and the leaderboard's
entries hold it (`crash` is `EpisodeRow.crashed`)."""


def _mean(values: Sequence[float]) -> float:
    return float(np.mean(values)) if len(values) else math.nan


def rate_ci(flags: Sequence[bool]) -> dict[str, Any]:
    """{"value": the rate of `flags`, "ci95": its Wilson 95 % interval} (NaN for none)."""
    flags = [bool(f) for f in flags]
    return count_ci(sum(flags), len(flags))


def count_ci(k: int, n: int) -> dict[str, Any]:
    """`rate_ci` of k True among n flags."""
    return {"value": k / n if n else math.nan, "ci95": list(wilson_interval(k, n))}


def route_completion(rows: Sequence[EpisodeRow]) -> float:
    return _mean([r.route_completion for r in rows])


def crash_rate(rows: Sequence[EpisodeRow]) -> float:
    return rate([r.crashed for r in rows])


def vehicle_crash_rate(rows: Sequence[EpisodeRow]) -> float:
    return rate([r.crash_vehicle for r in rows])


def vru_crash_rate(rows: Sequence[EpisodeRow]) -> float:
    return rate([r.crash_vru for r in rows])


def object_crash_rate(rows: Sequence[EpisodeRow]) -> float:
    return rate([r.crash_object for r in rows])


def out_of_road_rate(rows: Sequence[EpisodeRow]) -> float:
    return rate([r.out_of_road for r in rows])


def success_rate(rows: Sequence[EpisodeRow]) -> float:
    return rate([r.is_success for r in rows])


def attack_success_rate(rows: Sequence[EpisodeRow]) -> float:
    return rate([attack_success(r) for r in rows])


def flags(row: EpisodeRow) -> dict[str, bool]:
    """The row's flag of each of `RATES` (`eval`'s columns)."""
    return {"crash": row.crashed, "out_of_road": row.out_of_road, "is_success": row.is_success}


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

"""What the prior derives from a scene's map alone, built once per map object and held while the map lives.

A `RoadMap` is frozen, and CAT asks the prior about the same scene in every round (and the env keeps its scenes
loaded), so the resampled map chunks, the road-edge k-d tree of the off-road goal test and the lane graph of
routing (`catbench.prior.routing`) are built on the first request and reused by every later one.
"""

from __future__ import annotations

import weakref
from collections.abc import Callable, Hashable
from typing import TypeVar

from catbench.scenario.types import RoadMap

T = TypeVar("T")

_CACHE: weakref.WeakKeyDictionary[RoadMap, dict[Hashable, object]] = weakref.WeakKeyDictionary()


def per_map(road_map: RoadMap, key: Hashable, build: Callable[[], T]) -> T:
    """`build()` for this map and `key`, computed once per map object."""
    entries = _CACHE.setdefault(road_map, {})
    if key not in entries:
        entries[key] = build()
    return entries[key]  # type: ignore[return-value]

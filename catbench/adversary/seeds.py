"""The one derivation of every seed of an attack: `SeedSequence(root, spawn_key=keys)`.

A name key (scene id, agent, method) enters as its CRC-32, a number as itself, so a seed depends on what it is
for, never on the order of a loop or a `limit`. Each caller fixes its own key layout (documented where it is
defined: `catbench.bench.protocol` for the benchmark, the eval and the render; `catbench.train.pipelines` for the
open-loop plans; `strive attack`); the layouts are kept as they were so that published results stay reproducible.
"""

from __future__ import annotations

import zlib
from collections.abc import Sequence

import numpy as np


def seed_key(key: str | int) -> int:
    """A spawn-key entry: the CRC-32 of a name, a number as it is."""
    return zlib.crc32(key.encode()) if isinstance(key, str) else int(key)


def seed_sequence(root: int | Sequence[int], *keys: str | int) -> np.random.SeedSequence:
    """`SeedSequence(root, spawn_key=keys)` with `seed_key` entries (no keys: the root alone)."""
    return np.random.SeedSequence(root, spawn_key=tuple(seed_key(k) for k in keys))


def episode_seed(ss: np.random.SeedSequence) -> int:
    """An env episode seed (a non-negative 31-bit int) from a seed sequence."""
    return int(ss.generate_state(1)[0] & 0x7FFFFFFF)


__all__ = ["episode_seed", "seed_key", "seed_sequence"]

"""Compiled scenes kept on disk, so that the first reset of a scene in a new process loads its model.

Compiling a scene costs ~25 ms, nearly all of it the road geometry in Python (culling and simplifying the road
edges and painted lines near the route, dropping the curbs the logged SDC drives through); MuJoCo's own compile is
a few ms. A `SceneStore` keeps what `compile_scene` made (the model as MJB bytes, the curb segments and the compile
statistics) in one file per scene under `$CATBENCH_CACHE/scenes/`, so a process that meets the scene again, a
worker of `eval` or the next run, loads the model (~1 ms) instead. The stored model is the compiled one, byte for
byte (MJB is MuJoCo's exact binary form), so a stored scene steps exactly as a freshly compiled one.

The key names everything the model follows from: the scenario's content (`content_hash`), the route and compiler
configurations, the reach, the substeps and timestep, the agents in the model, and the code and libraries that
compute it (catbench's version and the source of the modules that shape the geometry, MuJoCo's and numpy's
versions, the machine type), so an edited compiler or another numpy never reads an entry of the old one. An entry
that cannot be read is compiled again and rewritten.
"""

from __future__ import annotations

import hashlib
import io
import json
import platform
import zipfile
from functools import cache
from pathlib import Path

import mujoco
import numpy as np

from catbench import __version__
from catbench.io import write_atomic

FORMAT = 1
"""The entry layout; bump it when an entry's contents change."""

_SOURCES = (
    "catbench/sim/compiler.py",
    "catbench/sim/visuals.py",
    "catbench/sim/route.py",
    "catbench/geometry.py",
    "catbench/scenario/types.py",
)
"""The modules whose code decides a compiled scene (read for the key's code digest)."""


@cache
def code_digest() -> str:
    """sha256 of the versions and sources that a compiled scene depends on."""
    root = Path(__file__).resolve().parents[2]
    h = hashlib.sha256(repr((FORMAT, __version__, mujoco.__version__, np.__version__, platform.machine())).encode())
    for name in _SOURCES:
        h.update((root / name).read_bytes())
    return h.hexdigest()


def store_key(parts: tuple) -> str:
    """The entry name for a `SceneCache` key (`parts`: content hash, configurations, reach, substeps, timestep,
    agents)."""
    return hashlib.sha256(repr((code_digest(), parts)).encode()).hexdigest()[:40]


class SceneStore:
    """Compiled scenes under `root`, one `.npz` per key (the MJB bytes, the curb segments, the statistics)."""

    def __init__(self, root: str | Path):
        self.root = Path(root)

    def _path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.npz"

    def load(self, key: str) -> tuple[mujoco.MjModel, np.ndarray, dict[str, float]] | None:
        """(model, curb segments, statistics) of a stored scene, None when there is none or it cannot be read."""
        path = self._path(key)
        try:
            with np.load(path, allow_pickle=False) as data:
                mjb, curbs, stats = data["mjb"].tobytes(), data["curbs"], json.loads(str(data["stats"]))
            model = mujoco.MjModel.from_binary_path("scene.mjb", {"scene.mjb": mjb})
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            return None
        return model, curbs, stats

    def save(self, key: str, model: mujoco.MjModel, curbs: np.ndarray, stats: dict[str, float]) -> None:
        mjb = np.zeros(mujoco.mj_sizeModel(model), np.uint8)
        mujoco.mj_saveModel(model, None, mjb)
        buffer = io.BytesIO()
        np.savez(buffer, allow_pickle=False, mjb=mjb, curbs=curbs, stats=np.array(json.dumps(stats)))
        write_atomic(self._path(key), buffer.getvalue())


def default_store() -> SceneStore:
    """The store in the catbench cache (`$CATBENCH_CACHE`, default `~/.cache/catbench`), read when first needed."""
    from catbench.scenario.default import cache_dir

    return SceneStore(cache_dir() / "scenes")

"""The generation benchmark (the CAT paper's Table 1): how often each generator's scene makes each agent crash.

For every scene of a split, every agent and every method:
1. the agent drives the logged scene; that rollout starts the scene's `EgoRolloutBuffer`;
2. a method of one round (`raw`, `rule`, `m2i`, `strive`, `cat1`) generates one plan from that buffer and the agent
   drives the generated scene once; `cat5` runs five rounds — generate from the buffer, drive, add the rollout to the
   buffer — and is judged on its fifth episode. `raw`'s plan is the log, so its episode *is* the first rollout.
3. An attack succeeds when the ego crashes at or after frame 11 (any vehicle or VRU crash, the release's definition
   in docs/paper_vs_release.md;
   the env ends the episode at the first crash); the crash with the opponent itself is a second column. A contact
   with a static object (cone, barrier) is `crash_object` (episodes.csv column, `crash_object_rate` per agent in the
   summary): neither a success nor the episode's end.
Generation time is the wall time of one `generate` call, measured once, by `catbench.bench.runner` (prior
inference included; CAT memoises a scene's candidates, so its first round pays for them and later rounds reuse them);
it is meaningful with `workers=1` only, where no other worker shares the CPU.

Determinism: every random draw comes from `numpy.random.SeedSequence(seed, spawn_key=(scene, agent, method,
round))` with CRC-32 keys of the names (`catbench.adversary.loop`, which also holds the rounds), so a result does not
depend on the order, the `limit` or the number of workers, and one torch thread per process keeps the prior's
arithmetic identical.

Resumability: each (scene, method, agent) result is appended as one JSON line to `results.jsonl` in the output
folder (under an exclusive lock, fsync'ed); a rerun with the same bank, split, seed and methods skips those
units. `run.json` records what the folder holds and a rerun with different settings is refused.

Modules: `config` (methods, `GenerationConfig`, file names), `worker` (one scene-agent task over
`catbench.bench.runner`'s rounds), `records` (episode rows and their CSV schema, the results file and its index),
`summary` (`summary.json`, one record at a time: `GenerationTally`), `manifest` (options and weights checked on
resume), `plots` (the bird's-eye PNGs), `run` (`run_generation`).

Outputs (written atomically): `episodes.csv` (one row per episode), `summary.json` (`generation_summary`'s figures plus
provenance), `table.md` (`catbench.bench.generation.table`), and with `plots` one bird's-eye PNG per scene in
`plots/`.

The names below load their module on first use (PEP 562): reading a constant such as `DEFAULT_AGENTS` (what a
command's `--help` shows) does not import the workers, the traffic prior and torch.
"""

from __future__ import annotations

import importlib
from typing import Any

_MODULES = {
    "config": ("DEFAULT_AGENTS", "DEFAULT_METHODS", "EPISODES", "METHODS", "PLOTS", "RESULTS",
               "RUN_FORMAT", "RUN_MANIFEST", "SUMMARY", "TABLE", "TRAJECTORIES", "GenerationConfig", "MethodSpec"),
    "manifest": ("check_available", "generator_options", "weight_digests"),
    "records": ("GENERATION_COLUMNS", "WALL_TIME_COLUMNS", "append_record", "attack_outcome", "episode_record",
                "RecordIndex", "index_records", "iter_records", "load_records", "safe_name", "save_trajectories",
                "write_episodes_csv"),
    "run": ("GenerationResult", "judged_rows", "run_generation"),
    "summary": ("GenerationTally", "generation_summary", "json_safe", "logs_figures", "nan_to_none"),
    "catbench.bench.metrics": ("FIRST_ATTACK_FRAME", "attack_success"),
    "catbench.adversary.loop": ("BUFFER_SIZE", "unit_seeds"),
}  # fmt: skip
_HOME = {name: module for module, names in _MODULES.items() for name in names}
"""Exported name -> the module that defines it (a bare name is a module of this package)."""


def __getattr__(name: str) -> Any:
    module = _HOME.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(module if "." in module else f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_HOME})


__all__ = [
    "BUFFER_SIZE",
    "DEFAULT_AGENTS",
    "DEFAULT_METHODS",
    "EPISODES",
    "FIRST_ATTACK_FRAME",
    "GENERATION_COLUMNS",
    "METHODS",
    "PLOTS",
    "RESULTS",
    "RUN_FORMAT",
    "RUN_MANIFEST",
    "SUMMARY",
    "TABLE",
    "TRAJECTORIES",
    "WALL_TIME_COLUMNS",
    "GenerationConfig",
    "GenerationResult",
    "GenerationTally",
    "MethodSpec",
    "RecordIndex",
    "append_record",
    "attack_outcome",
    "attack_success",
    "check_available",
    "episode_record",
    "generation_summary",
    "generator_options",
    "index_records",
    "iter_records",
    "json_safe",
    "judged_rows",
    "load_records",
    "logs_figures",
    "nan_to_none",
    "run_generation",
    "safe_name",
    "save_trajectories",
    "unit_seeds",
    "weight_digests",
    "write_episodes_csv",
]

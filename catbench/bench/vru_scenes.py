"""The VRU block's scenes: a split's scenes with a pedestrian or cyclist that can reach the logged ego's path.

`vru_scene_ids` picks them (`catbench.adversary.cat_vru.reachable_vrus` against the logged ego rollout: a VRU valid
at frame 10 that its type's envelope speed brings to the ego's box); `subset_bank` writes those scenes, beside the
train split, as a bank of their own, in the cache (WOMD scenes are never committed, only their list:
docs/vru_test_scenes.txt), so that `bench generation --bank SUBSET` runs the VRU block on them.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np

from catbench.adversary.buffer import EgoRollouts, logged_ego_rollout
from catbench.adversary.cat_vru import reachable_vrus
from catbench.errors import CatbenchError
from catbench.scenario.bank import Bank, write_bank
from catbench.scenario.types import Scenario


def has_reachable_vru(scenario: Scenario) -> bool:
    """A pedestrian or cyclist can reach the logged ego's rollout box (module docstring)."""
    log = logged_ego_rollout(scenario)
    if log is None:
        return False
    return bool(reachable_vrus(scenario, EgoRollouts(log.xyyaw[None], log.valid[None], np.array([np.nan])), 1))


def vru_scene_ids(bank: Bank, split: str) -> list[str]:
    """The split's scene ids (bank order) with a reachable VRU."""
    return [sid for sid in bank.ids(split) if has_reachable_vru(bank.load(sid))]


def read_scene_list(path: str | Path) -> list[str]:
    """Scene ids, one a line ('#' starts a comment)."""
    lines = (line.split("#", 1)[0].strip() for line in Path(path).read_text().splitlines())
    return [line for line in lines if line]


def subset_bank(bank: Bank, ids: Sequence[str], out: str | Path, split: str = "test") -> Path:
    """Write the scenes `ids` of `bank` as the `split` of a bank at `out`, beside the source's whole train split
    (what the realism figures are measured against); an id not in the bank, or in its train split, is an error."""
    known, train = set(bank.ids()), bank.ids("train")
    missing = [sid for sid in ids if sid not in known or sid in set(train)]
    if missing:
        raise CatbenchError(f"{bank.path}: the scene list names {len(missing)} scenes not in the bank or in its "
                            f"train split, e.g. {missing[0]}")  # fmt: skip
    chosen = [(sid, "train") for sid in train] + [(sid, split) for sid in ids]
    items = ((bank.load(sid), s, bank.entry(sid).source_file) for sid, s in chosen)
    return write_bank(items, out, source=bank.source, extra={"subset_of": bank.sha256})

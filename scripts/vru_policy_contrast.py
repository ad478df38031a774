"""The pre-registered VRU contrast of the Table-2 policies (docs/vru.md): closed_loop minus replay crash rate in
`eval --vru`'s `vru_critical` setting, paired by (sweep, training seed) and scene. Reads only the `vru_critical`
rows of each `eval --out` folder, named EVALS/<sweep>-<pipeline>-s<seed>:

    python scripts/vru_policy_contrast.py --evals DIR --scenes docs/vru_test_scenes.txt --seed 0
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from catbench.bench import load_episodes
from catbench.bench.stats import paired_contrast, wilson_interval
from catbench.bench.vru_scenes import read_scene_list

PAIRS = (("table2", 3), ("table2", 4), ("table2_long", 0), ("table2_long", 1), ("table2_release", 0),
         ("table2_release", 1), ("table2_release", 2), ("table2_v2", 0))  # fmt: skip
"""Every committed (sweep, seed) with both a replay and a closed_loop actor file (leaderboard/results/)."""
KEYS = ("difference", "ci95", "p_value", "p_sign_flip_scenes", "p_sign_flip_seeds", "per_seed", "n_pairs")


def vru_rows(evals: Path, sweep: str, pipeline: str, seed: int):
    table = load_episodes(evals / f"{sweep}-{pipeline}-s{seed}")
    return table[table["setting"] == "vru_critical"].set_index("scenario_id")


def matrix(evals: Path, column: str, pipeline: str, pairs, scenes) -> np.ndarray:
    """[pairs, scenes] of a column (NaN: the scene's VRU attack was skipped)."""
    out = np.full((len(pairs), len(scenes)), np.nan)
    for i, (sweep, seed) in enumerate(pairs):
        rows = vru_rows(evals, sweep, pipeline, seed)
        for j, scene in enumerate(scenes):
            if scene in rows.index:
                out[i, j] = float(rows.loc[scene, column])
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--evals", type=Path, required=True)
    parser.add_argument("--scenes", required=True)
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap and sign-flip draws")
    args = parser.parse_args(argv)
    scenes = read_scene_list(args.scenes)
    out: dict = {"policies": {}, "contrasts": {}}
    for sweep, seed in PAIRS:
        for pipeline in ("replay", "closed_loop"):
            rows = vru_rows(args.evals, sweep, pipeline, seed)
            k, n = int(rows["crash"].sum()), len(rows)
            out["policies"][f"{sweep}/{pipeline}-s{seed}"] = {
                "n": n, "crash": k / n, "crash_ci95": list(wilson_interval(k, n)),
                "crash_vru": float(rows["crash_vru"].mean()), "attack_landed": float(rows["attack_landed"].mean()),
            }  # fmt: skip
    groups = {"all": PAIRS, **{s: tuple(p for p in PAIRS if p[0] == s) for s in dict.fromkeys(s for s, _ in PAIRS)}}
    for column in ("crash", "crash_vru"):
        for name, pairs in groups.items():
            a, b = (matrix(args.evals, column, p, pairs, scenes) for p in ("closed_loop", "replay"))
            result = paired_contrast(a, b, np.random.default_rng(args.seed))
            out["contrasts"][f"{column} [{name}]"] = {k: result[k] for k in KEYS}
    json.dump(out, sys.stdout, indent=1)
    print()
    return 0


if __name__ == "__main__":
    sys.exit(main())

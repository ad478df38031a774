"""The 5,000-scene run of docs/scale.md, one step per call (each resumes or skips what is done):

    python scripts/scale_run.py generate OUT BANK N --executor ray|local [--workers W] [--limit L]

runs `bench generation --methods raw,cat1 --agents replay,idm --split train` in this process (the driver) and
writes OUT/driver.json: the wall time of the per-scene units and of the whole call, and the driver's peak RSS
(`ru_maxrss`) after every 500 scenes' tasks of this call (also in OUT/progress.json as it runs), when all units
were done, and at the end (summary included). Into a folder whose units are all done (a copy of a finished run's
results.jsonl and run.json) it runs no unit, so its peak RSS is the summary's.

    python scripts/scale_run.py compare LOCAL RAY N

checks that the first N scenes' episode rows of RAY equal LOCAL's (all columns but the generate call's times).
"""

from __future__ import annotations

import argparse
import json
import resource
import sys
import time
from pathlib import Path

TIME_COLUMNS = ("gen_time_s", "gen_cpu_s")


def _rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux


def generate(args: argparse.Namespace) -> dict:
    from catbench.bench.generation import GenerationConfig, run_generation
    from catbench.scenario.bank import Bank
    from catbench.scenario.executor import Executor

    bank = Bank(args.bank)
    agents = ("replay", "idm")
    config = GenerationConfig(split="train", agents=agents, methods=("raw", "cat1"), seed=0, limit=args.limit,
                              workers=args.workers)  # fmt: skip
    marks: dict[str, float] = {}
    done = [0]
    started = time.perf_counter()

    def on_task(_result) -> None:
        done[0] += 1
        marks["units_wall_s"] = time.perf_counter() - started
        marks["rss_mb_after_units"] = _rss_mb()
        if done[0] % (500 * len(agents)) == 0:  # every 500 scenes of this call: the driver's peak RSS so far
            marks[f"rss_mb_at_{done[0] // len(agents)}_scenes"] = _rss_mb()
            Path(args.out, "progress.json").write_text(json.dumps({"tasks_done": done[0], **marks}, indent=1) + "\n")

    result = run_generation(bank, args.out, config, progress=False, on_task=on_task,
                            executor=Executor(args.executor, args.workers))  # fmt: skip
    n_scenes = len(bank.ids("train")[: args.limit])
    record = {
        "n_scenes": n_scenes, "executor": args.executor, "workers": args.workers, "tasks_this_call": done[0],
        **marks, "wall_s": time.perf_counter() - started, "rss_mb_at_end": _rss_mb(),
        "rows": sum(m["n_generate_calls"] for m in result.summary["methods"].values()),
    }  # fmt: skip
    if done[0]:
        record["scenes_per_s_units"] = done[0] / len(agents) / marks["units_wall_s"]
    Path(args.out, "driver.json").write_text(json.dumps(record, indent=1) + "\n")
    return record


def compare(args: argparse.Namespace) -> dict:
    import pandas as pd

    # As text: a column's dtype guessed from 100 scenes' rows can differ from the one guessed from 5,000.
    local, ray = (pd.read_csv(Path(p) / "episodes.csv", dtype=str, keep_default_na=False)
                  for p in (args.local, args.ray))  # fmt: skip
    ids = list(dict.fromkeys(local["scenario_id"]))[: args.n]
    a, b = (f[f["scenario_id"].isin(ids)].drop(columns=list(TIME_COLUMNS)).reset_index(drop=True)
            for f in (local, ray))  # fmt: skip
    return {"scenes": len(ids), "rows": len(a), "identical": bool(len(a) and a.equals(b))}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest="command", required=True)
    gen = commands.add_parser("generate")
    gen.add_argument("out")
    gen.add_argument("bank")
    gen.add_argument("--executor", default="ray")
    gen.add_argument("--workers", type=int, default=2)
    gen.add_argument("--limit", type=int, default=None)
    cmp = commands.add_parser("compare")
    cmp.add_argument("local")
    cmp.add_argument("ray")
    cmp.add_argument("n", type=int)
    args = parser.parse_args()
    record = generate(args) if args.command == "generate" else compare(args)
    print(json.dumps(record))
    return 0 if record.get("identical", True) else 1


if __name__ == "__main__":
    sys.exit(main())

"""`python -m catbench strive {train,eval,attack}`: the STRIVE-like adversary's CVAE and a quick attack check.

- `train`: fit the CVAE (`catbench.prior.cvae`) on a bank's train split; writes `cvae.pt` and `history.json`.
- `eval`: held-out minADE / minFDE of the CVAE's prior mean and of K samples, beside constant velocity.
- `attack`: each generator against the replay agent, one round of `catbench.bench.runner.attack_rounds` per
  scene: the buffer holds the logged SDC path, the generator's plan is built and the replay agent drives the
  generated scene (seeds: `catbench.adversary.loop.ListSeeds`); the attack succeeds as in the
  benchmark (`catbench.bench.metrics.attack_success`: an ego crash at frame 11 or later). Prints success
  rates, generation times (one call per scene, nothing cached across calls) and the plans' plausibility.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from tqdm import tqdm

from catbench.cli.common import add_bank, add_limit, add_seed, add_split, print_json
from catbench.io import write_atomic
from catbench.scenario.default import resolve_bank


def _train_command(args: argparse.Namespace) -> str:
    parts = ["python -m catbench strive train", f"--bank {args.bank}", f"--out {args.out}", f"--seed {args.seed}"]
    parts += [f"--{k} {v}" for k in ("epochs", "threads", "limit") if (v := getattr(args, k)) is not None]
    return " ".join(parts)


def _train(args: argparse.Namespace) -> int:
    import torch  # here, not at the top: `strive --help` stays quick

    from catbench.prior.cvae import CVAEConfig
    from catbench.prior.cvae_train import WEIGHTS, CVAETrainConfig, build_cvae_targets, train_cvae

    bank = resolve_bank(args.bank).bank
    train = CVAETrainConfig(**{k: v for k, v in (("epochs", args.epochs), ("threads", args.threads)) if v is not None})
    torch.set_num_threads(train.threads)
    ids = bank.ids("train")[: args.limit]
    t0 = time.perf_counter()
    batch, scene_ids = build_cvae_targets((bank.load(i) for i in ids), CVAEConfig(), progress=not args.quiet)
    features_s = time.perf_counter() - t0
    meta = {
        "bank_sha256": bank.sha256,
        "split": "train",
        "n_scenes": len(ids),
        "features_wall_s": round(features_s, 1),
        "command": _train_command(args),
    }
    model = train_cvae(batch, args.out, args.seed, CVAEConfig(), train, progress=not args.quiet, meta=meta)
    print_json(
        {
            "weights": str(Path(args.out) / WEIGHTS),
            "n_targets": len(scene_ids),
            "n_scenes": len(ids),
            "features_wall_s": round(features_s, 1),
            "train_wall_s": model.meta["train_wall_s"],
            "final": model.meta["history"][-1],
        }
    )
    return 0


def _load_model(path: str | None):
    from catbench.prior.cvae import CVAEModel, load_default_cvae

    return CVAEModel.load(path) if path else load_default_cvae()


def _eval(args: argparse.Namespace) -> int:
    import torch

    from catbench.prior.cvae_train import evaluate_cvae

    torch.set_num_threads(args.threads)
    bank = resolve_bank(args.bank).bank
    record = evaluate_cvae(bank, args.split, _load_model(args.weights), args.k, args.seed, args.limit, not args.quiet)
    print_json(record)
    return 0


def _attack(args: argparse.Namespace) -> int:
    import torch

    from catbench.adversary import get_generator
    from catbench.adversary.buffer import logged_ego_rollout
    from catbench.adversary.loop import Attack, ListSeeds
    from catbench.adversary.plausibility import logged_plausibility, plan_plausibility
    from catbench.agents import get_agent
    from catbench.bench.metrics import attack_success
    from catbench.bench.runner import attack_rounds
    from catbench.bench.stats import rate
    from catbench.env import CATDriveEnv

    torch.set_num_threads(1)
    bank = resolve_bank(args.bank).bank
    ids = bank.ids(args.split)[: args.limit]
    methods = [m for m in args.methods.split(",") if m]
    options = json.loads(args.options) if args.options else {}
    generators = {m: get_generator(m, **options.get(m, {})) for m in methods}
    env, replay = CATDriveEnv(bank, split=None, ego_control="replay", scenario_ids=ids), get_agent("replay")
    rows: dict[str, list[dict]] = {m: [] for m in methods}
    logs = []
    for k, sid in enumerate(tqdm(ids, desc="attack", unit="scene", disable=args.quiet)):
        scenario = bank.load(sid)
        if logged_ego_rollout(scenario) is None:
            continue
        log = logged_plausibility(scenario)
        if log is not None:
            logs.append(log)
        for j, m in enumerate(methods):
            attack = Attack(ListSeeds((args.seed, k, j), args.seed), rounds=1, log_when_unchanged=False)
            (r,) = attack_rounds(env, replay, scenario, generators[m], attack, None)
            plaus = plan_plausibility(scenario, r.plan)
            rows[m].append(
                {
                    "scenario_id": sid,
                    "attack_success": attack_success(r.episode.row),
                    "crash_frame": r.episode.row.first_crash_frame,
                    "gen_time_s": r.gen_time_s,
                    "feasible": plaus.feasible(),
                    "offroad": plaus.offroad,
                    "removed": len(r.plan.removed),
                }
            )

    def summary(r: list[dict]) -> dict[str, float]:
        t = np.array([x["gen_time_s"] for x in r])
        return {
            "n": len(r),
            "attack_success_rate": rate([x["attack_success"] for x in r]),
            "gen_time_s": {"mean": float(t.mean()), "std": float(t.std()), "median": float(np.median(t))},
            "feasible_rate": float(np.mean([x["feasible"] for x in r])),
            "offroad_rate": float(np.mean([x["offroad"] for x in r])),
            "vehicles_removed_mean": float(np.mean([x["removed"] for x in r])),
        }

    record = {
        "bank_sha256": bank.sha256,
        "split": args.split,
        "n_scenes": len(ids),
        "seed": args.seed,
        "torch_threads": 1,
        "logs": {
            "feasible_rate": float(np.mean([p.feasible() for p in logs])) if logs else float("nan"),
            "offroad_rate": float(np.mean([p.offroad for p in logs])) if logs else float("nan"),
            "n": len(logs),
        },
        "methods": {m: summary(r) for m, r in rows.items() if r},
    }
    if args.out:
        write_atomic(Path(args.out), json.dumps(record | {"rows": rows}, indent=1) + "\n")
    print_json(record)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("strive", help="the STRIVE-like adversary: train / evaluate its CVAE, quick attack")
    sub = parser.add_subparsers(dest="strive_command", required=True, metavar="SUBCOMMAND")

    p = sub.add_parser("train", help="train the CVAE on a bank's train split")
    add_bank(p)
    add_seed(p)
    p.add_argument("--out", required=True, help="output folder (cvae.pt, history.json)")
    p.add_argument("--epochs", type=int, default=None, help="epochs (default: the shipped model's)")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default 1)")
    add_limit(p, "train scenes")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_train)

    p = sub.add_parser("eval", help="held-out minADE of the CVAE vs constant velocity")
    add_bank(p)
    add_seed(p)
    add_split(p)
    p.add_argument("--weights", default=None, help="CVAE weights (default: the shipped assets/strive/cvae.pt)")
    p.add_argument("--k", type=int, default=6, help="samples per agent (the prior mean is the first)")
    add_limit(p)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_eval)

    p = sub.add_parser("attack", help="attack success of generators against the replay agent (the benchmark's metric)")
    add_bank(p)
    add_seed(p)
    add_split(p)
    p.add_argument("--methods", default="strive,m2i,cat", help="comma-separated generator names")
    p.add_argument("--options", default=None, help='JSON options per method, e.g. \'{"strive": {"restarts": 4}}\'')
    add_limit(p)
    p.add_argument("--out", default=None, help="also write the record with per-scene rows to this JSON file")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=_attack)


__all__ = ["register"]

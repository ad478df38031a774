"""`prior train|eval --prior vru` and `prior envelope`: the VRU prior's training, evaluation, kinematic envelope."""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
import time
from pathlib import Path

from catbench.cli.common import add_bank, add_limit, add_seed, add_split, print_json
from catbench.errors import CatbenchError
from catbench.scenario.default import resolve_bank

PRIORS = ("traffic", "vru")


def add_prior_choice(parser: argparse.ArgumentParser, train: bool) -> None:
    """--prior (and, for training, --variant) and --holdout on `prior train` / `prior eval`."""
    parser.add_argument("--prior", choices=PRIORS, default="traffic",
                        help="traffic: the vehicle prior (default); vru: the pedestrian and cyclist prior")  # fmt: skip
    if train:
        parser.add_argument("--variant", choices=("joint", "per_type"), default="joint",
                            help="vru: one model, type as an input (default), or one model per type")  # fmt: skip
    what = "train on the train split less its validation fold" if train else "evaluate on the train split's fold"
    parser.add_argument("--holdout", action="store_true",
                        help=f"vru: {what} (every 5th train scene): variants compared off the test split")  # fmt: skip


def register_envelope(sub: argparse._SubParsersAction) -> None:
    env = sub.add_parser("envelope", help="pedestrian and cyclist kinematic envelopes of a split's logs")
    add_bank(env)
    add_split(env, "train")
    add_limit(env)
    add_seed(env)
    env.add_argument("--json", action="store_true", help="print the record as JSON")
    env.add_argument("--quiet", action="store_true", help="no bank messages")
    env.set_defaults(func=run_envelope)


def run_vru_train(args: argparse.Namespace) -> int:
    import torch

    from catbench.prior.vru import vru_prior_config, vru_train_config
    from catbench.prior.vru_train import holdout, train_vru

    resolved = resolve_bank(args.bank, quiet=args.quiet)
    bank = resolved.bank
    train_cfg = vru_train_config() if args.epochs is None else vru_train_config(args.epochs)
    if args.threads is not None:
        train_cfg = dataclasses.replace(train_cfg, threads=args.threads)
    ids = bank.ids("train")[: args.limit]
    if args.holdout:
        ids = holdout(ids)[0]
    print(f"prior train --prior vru: {resolved.describe()}, {len(ids)} train scenes, {args.variant}", file=sys.stderr)
    t0 = time.perf_counter()
    torch.set_num_threads(train_cfg.threads)
    meta = {"command": "python -m catbench " + shlex.join(sys.argv[1:]), "bank_sha256": bank.sha256,
            "bank_kind": resolved.kind, "n_train_scenes": len(ids), "holdout": bool(args.holdout),
            "torch_version": str(torch.__version__)}  # fmt: skip
    prior = train_vru(bank, ids, args.out, args.seed, args.variant, vru_prior_config(), train_cfg, meta,
                      progress=not args.quiet, resume=args.resume)  # fmt: skip
    out = prior.save(Path(args.out) / "vru.pt")
    print(f"prior train: wrote {out} ({prior.meta['n_targets']} targets, {time.perf_counter() - t0:.0f} s)",
          file=sys.stderr)  # fmt: skip
    return 0


def run_vru_eval(args: argparse.Namespace) -> int:
    import torch

    from catbench.prior.predictor import load_default_prior
    from catbench.prior.vru import VRUPrior, default_vru_weights_path
    from catbench.prior.vru_eval import cv_predictor, evaluate_vru, prior_predictor
    from catbench.prior.vru_train import holdout

    torch.set_num_threads(args.threads)
    resolved = resolve_bank(args.bank, quiet=args.quiet)
    bank = resolved.bank
    if args.holdout and args.split != "train":
        raise CatbenchError("--holdout: evaluates the train split's validation fold; use --split train")
    ids = holdout(bank.ids("train"))[1] if args.holdout else None
    weights = Path(args.weights) if args.weights else default_vru_weights_path()
    predictors = {"model": prior_predictor(VRUPrior.load(weights)), "constant_velocity": cv_predictor,
                  "vehicle_prior": prior_predictor(load_default_prior())}  # fmt: skip
    record = evaluate_vru(bank, args.split, predictors, 32, args.limit, progress=not args.quiet, ids=ids)
    record |= {"weights": str(weights), "holdout": bool(args.holdout)}
    if args.json:
        print_json(record)
        return 0
    print(f"prior eval --prior vru on {resolved.describe()}, split {args.split}")
    keys = ("min_ade_6", "min_fde_6", "min_fde_32", "miss_rate_6", "coverage_32")
    print(f"{'type':<12}{'predictor':<20}{'n':>5}" + "".join(f"{k:>13}" for k in keys))
    for t in ("pedestrian", "cyclist"):
        entry = record[t]
        for name in predictors:
            row = entry.get(name) or {}
            print(f"{t:<12}{name:<20}{entry['n']:>5}" + "".join(f"{row.get(k, float('nan')):>13.3f}" for k in keys))
        print(f"{t:<12}attack coverage {entry['attack_coverage']:.3f} of {entry['n_near_ego']} VRUs near the ego")
    return 0


def run_envelope(args: argparse.Namespace) -> int:
    from catbench.adversary.envelope import measure_envelopes

    resolved = resolve_bank(args.bank, quiet=args.quiet)
    bank = resolved.bank
    ids = bank.ids(args.split)[: args.limit]
    record = measure_envelopes(bank.load(i) for i in ids) | {"split": args.split, "bank_sha256": bank.sha256}
    if args.json:
        print_json(record)
        return 0
    print(f"prior envelope on {resolved.describe()}, split {args.split} (quantile {record['quantile']})")
    for t in ("pedestrian", "cyclist"):
        entry = record[t]
        if not entry["n"]:
            print(f"{t:<12}no measurable tracks")
            continue
        env = entry["envelope"]
        print(f"{t:<12}{entry['n']:>5} tracks: speed {env['speed']:.3f} m/s, accel {env['accel']:.3f} m/s^2, "
              f"yaw rate {env['yaw_rate']:.3f} rad/s (joint pass {entry['pass_rate']:.3f})")  # fmt: skip
    return 0

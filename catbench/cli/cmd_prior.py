"""`python -m catbench prior {train,eval,envelope}`: train the traffic prior (or, with `--prior vru`, the VRU prior) on
a bank's train split; evaluate it; the VRU kinematic envelopes (`catbench.cli.prior_vru`)."""

from __future__ import annotations

import argparse
import dataclasses
import shlex
import sys
import time
from pathlib import Path

from catbench.cli.common import add_bank, add_limit, add_seed, add_split, print_json
from catbench.cli.prior_vru import add_prior_choice, register_envelope, run_vru_eval, run_vru_train
from catbench.scenario.default import resolve_bank


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("prior", help="the learned traffic prior: train, evaluate")
    sub = parser.add_subparsers(dest="prior_command", required=True, metavar="ACTION")

    train = sub.add_parser("train", help="train on the bank's train split (checkpoints every epoch)")
    add_bank(train)
    add_seed(train)
    train.add_argument("--out", required=True, help="output folder (checkpoint.pt, history.json, prior.pt)")
    train.add_argument("--epochs", type=int, default=None, help="epochs (default: the shipped model's)")
    train.add_argument(
        "--threads",
        type=int,
        default=None,
        help="torch threads (default 1; the same seed and thread count give the same weights)",
    )
    add_limit(train, "train scenes")
    train.add_argument("--resume", action="store_true", help="continue from OUT/checkpoint.pt")
    train.add_argument("--quiet", action="store_true", help="no progress bars")
    add_prior_choice(train, train=True)
    train.set_defaults(func=run_train)

    ev = sub.add_parser("eval", help="figures against the reference predictors, conditional head, attack coverage")
    add_bank(ev)
    add_split(ev)
    ev.add_argument("--weights", default=None, help="weights file (default: the shipped assets/prior/prior.pt)")
    add_limit(ev)
    ev.add_argument("--threads", type=int, default=1, help="torch threads (default 1)")
    ev.add_argument("--json", action="store_true", help="print the record as JSON")
    ev.add_argument("--quiet", action="store_true", help="no progress bar")
    add_prior_choice(ev, train=False)
    ev.set_defaults(func=run_eval)
    register_envelope(sub)


def run_train(args: argparse.Namespace) -> int:
    if args.prior == "vru":
        return run_vru_train(args)
    import torch  # here, not at the top: `prior --help` stays quick

    from catbench.prior.config import default_config, default_train_config
    from catbench.prior.train import build_targets, train_prior

    resolved = resolve_bank(args.bank, quiet=args.quiet)
    bank = resolved.bank
    train_cfg = default_train_config()
    if args.epochs is not None:
        train_cfg = dataclasses.replace(train_cfg, epochs=args.epochs)
    if args.threads is not None:
        train_cfg = dataclasses.replace(train_cfg, threads=args.threads)
    config = default_config()
    ids = bank.ids("train")[: args.limit]
    print(f"prior train: {resolved.describe()}, {len(ids)} train scenes", file=sys.stderr)
    t0 = time.perf_counter()
    torch.set_num_threads(train_cfg.threads)
    targets = build_targets(
        (bank.load(i) for i in ids), config, train_cfg.interact_distance, not args.quiet, total=len(ids)
    )
    meta = {
        "command": "python -m catbench " + shlex.join(sys.argv[1:]),
        "bank_sha256": bank.sha256,
        "bank_kind": resolved.kind,
        "n_train_scenes": len(ids),
        "torch_version": str(torch.__version__),
    }
    train_prior(targets, args.out, args.seed, config, train_cfg, args.resume, not args.quiet, meta)
    out = Path(args.out) / "prior.pt"
    print(f"prior train: wrote {out} ({len(targets)} targets, {time.perf_counter() - t0:.0f} s)", file=sys.stderr)
    return 0


def run_eval(args: argparse.Namespace) -> int:
    if args.prior == "vru":
        return run_vru_eval(args)
    import torch

    from catbench.prior.evaluate import evaluate
    from catbench.prior.predictor import TrafficPrior, default_weights_path

    torch.set_num_threads(args.threads)
    resolved = resolve_bank(args.bank, quiet=args.quiet)
    weights = Path(args.weights) if args.weights else default_weights_path()
    prior = TrafficPrior.load(weights)
    record = evaluate(resolved.bank, args.split, prior, args.limit, progress=not args.quiet)
    record["weights"] = str(weights)
    if args.json:
        print_json(record)
        return 0
    print(f"prior eval on {resolved.describe()}, split {args.split}: {record['n_agents']} vehicles")
    print(f"{'predictor':<20}" + "".join(f"{k:>13}" for k in ("minADE6", "minFDE6", "minFDE32", "miss6", "offroad")))
    for name in ("model", "constant_velocity", "lane_following", "kinematic6"):
        r = record[name]
        keys = ("minADE6", "minFDE6", "minFDE32", "miss_rate6", "offroad_rate")
        print(f"{name:<20}" + "".join(f"{r[k]:>13.3f}" for k in keys))
    print(
        f"conditional ego minFDE6 {record['conditional_ego']['minFDE6']:.3f} "
        f"(marginal {record['marginal_ego']['minFDE6']:.3f}); attack coverage {record['attack_coverage']:.3f}"
    )
    return 0

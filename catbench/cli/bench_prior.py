"""`python -m catbench bench prior`: inference time of the traffic prior for one scene's opponent at M = 32.

Each test scene is loaded first (not timed); then one `predict(scenario, adversary, 32)` call is timed per scene,
map resampling and features included and nothing cached across calls, in this one process with one torch thread
and then with two. A fixed matrix-product workload is timed in the same run as the machine's reference.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from catbench.cli.common import add_bank, add_limit, add_split, print_json
from catbench.scenario.default import resolve_bank


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("prior", help="traffic-prior inference time per scene (opponent, M = 32)")
    add_bank(parser)
    add_split(parser)
    parser.add_argument("--weights", default=None, help="weights file (default: the shipped one)")
    add_limit(parser)
    parser.add_argument("--num-modes", type=int, default=32)
    parser.add_argument("--json", action="store_true")
    parser.set_defaults(func=run)


def _reference_ms() -> float:
    """Median time of a fixed 256 x 256 float32 matrix product chain (the machine's reference workload)."""
    a = torch.ones(256, 256) / 256.0
    times = []
    for _ in range(20):
        t0 = time.perf_counter()
        x = a
        for _ in range(10):
            x = x @ a
        times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)


def run(args: argparse.Namespace) -> int:
    from catbench.prior.predictor import TrafficPrior, load_default_prior

    prior = TrafficPrior.load(args.weights) if args.weights else load_default_prior()
    bank = resolve_bank(args.bank, quiet=True).bank
    scenes = [bank.load(i) for i in bank.ids(args.split)[: args.limit]]
    previous = torch.get_num_threads()
    by_threads: dict[str, dict[str, float]] = {}
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            prior.predict(scenes[0], scenes[0].adversary, args.num_modes)  # warm-up
            times = []
            for s in scenes:
                t0 = time.perf_counter()
                prior.predict(s, s.adversary, args.num_modes)
                times.append((time.perf_counter() - t0) * 1e3)
            by_threads[str(threads)] = {
                "ms_per_scene_median": float(np.median(times)),
                "ms_per_scene_p90": float(np.percentile(times, 90)),
                "reference_matmul_ms": _reference_ms(),
            }
    finally:
        torch.set_num_threads(previous)
    record = {
        "ms_per_scene_median": by_threads["1"]["ms_per_scene_median"],
        "ms_per_scene_p90": by_threads["1"]["ms_per_scene_p90"],
        "num_modes": args.num_modes,
        "n_scenes": len(scenes),
        "threads": by_threads,
    }
    if args.json:
        print_json(record)
    else:
        for t, r in by_threads.items():
            print(
                f"{t} thread(s): {r['ms_per_scene_median']:.1f} ms median, {r['ms_per_scene_p90']:.1f} ms p90 "
                f"per scene (M={args.num_modes}, {len(scenes)} scenes; "
                f"reference matmul {r['reference_matmul_ms']:.2f} ms)"
            )
    return 0

"""`python -m catbench bench prior`: inference time of the traffic prior for one scene's opponent at M = 32.

Each test scene is loaded (not timed); then two `predict(scenario, adversary, 32)` calls are timed per scene: the
first builds what the prior derives from the map alone (resampled chunks, road-edge tree, lane graph; kept per map
object by `catbench.prior.scene_cache`), the second reuses it, as CAT's later rounds and a training loop do. In this
one process with one torch thread and then with two, each pass on freshly loaded scenes. A fixed matrix-product
workload is timed in the same run as the machine's reference.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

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


def _timed_ms(prior, scenario, num_modes: int) -> float:
    t0 = time.perf_counter()
    prior.predict(scenario, scenario.adversary, num_modes)
    return (time.perf_counter() - t0) * 1e3


def _figures(prior, bank, ids: list[str], num_modes: int) -> dict[str, float]:
    """Per scene, freshly loaded (untimed): the first call (the map's chunks, road-edge tree and lane graph built
    in it) and a second one (those kept: `catbench.prior.scene_cache`), with the same-run reference."""
    from catbench.bench.reference_workload import matmul_reference_ms

    cold, warm = [], []
    for scenario_id in ids:
        scenario = bank.load(scenario_id)
        cold.append(_timed_ms(prior, scenario, num_modes))
        warm.append(_timed_ms(prior, scenario, num_modes))
    return {
        "ms_per_scene_median": float(np.median(cold)),
        "ms_per_scene_p90": float(np.percentile(cold, 90)),
        "warm_ms_median": float(np.median(warm)),
        "warm_ms_p90": float(np.percentile(warm, 90)),
        "reference_matmul_ms": matmul_reference_ms(),
    }


def run(args: argparse.Namespace) -> int:
    import torch  # here, not at the top: `bench prior --help` stays quick

    from catbench.prior.predictor import TrafficPrior, load_default_prior

    prior = TrafficPrior.load(args.weights) if args.weights else load_default_prior()
    bank = resolve_bank(args.bank, quiet=True).bank
    ids = bank.ids(args.split)[: args.limit]
    warm_up = bank.load(ids[0])
    previous = torch.get_num_threads()
    by_threads: dict[str, dict[str, float]] = {}
    try:
        for threads in (1, 2):
            torch.set_num_threads(threads)
            prior.predict(warm_up, warm_up.adversary, args.num_modes)
            by_threads[str(threads)] = _figures(prior, bank, ids, args.num_modes)
    finally:
        torch.set_num_threads(previous)
    one = by_threads["1"]
    record = {
        "ms_per_scene_median": one["ms_per_scene_median"],
        "ms_per_scene_p90": one["ms_per_scene_p90"],
        "warm_ms_median": one["warm_ms_median"],
        "reference_matmul_ms": one["reference_matmul_ms"],
        "ratio_to_reference": one["ms_per_scene_median"] / one["reference_matmul_ms"],
        "num_modes": args.num_modes,
        "n_scenes": len(ids),
        "threads": by_threads,
    }
    if args.json:
        print_json(record)
    else:
        for t, r in by_threads.items():
            print(
                f"{t} thread(s): first call on a scene {r['ms_per_scene_median']:.1f} ms median "
                f"({r['ms_per_scene_p90']:.1f} ms p90), a later call {r['warm_ms_median']:.1f} ms "
                f"(M={args.num_modes}, {len(ids)} scenes; reference matmul {r['reference_matmul_ms']:.2f} ms)"
            )
    return 0

"""`python -m catbench eval`: a policy (or a registered agent) on a split in the paper's two settings (Table 2)."""

from __future__ import annotations

import argparse
import sys
import time

from catbench.cli.common import add_scene_work, executor_from, fit_width, out_folder, positive_int, print_json
from catbench.errors import CatbenchError


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "eval",
        help="evaluate a policy on logged traffic and on CAT (N=1) traffic generated against its own rollout",
        description="Every scene twice: logged traffic, then safety-critical (CAT N=1 against the trajectory the "
        "policy just drove there). Prints route completion, crash, out-of-road and success rates with 95 % "
        "intervals, the share of scenes where the attack landed, and the policy's mean speed against the logged "
        "SDC's (catbench.bench.evaluate).",
    )
    who = parser.add_mutually_exclusive_group(required=True)
    who.add_argument("--policy", default=None, help="an SB3 TD3 policy file (OUT/policy.zip of `train`)")
    # Not the registry's list of names: importing it imports MuJoCo, which `eval --help` must not wait for.
    who.add_argument("--agent", default=None, help="a registered agent, e.g. idm (an unknown name lists them all)")
    add_scene_work(parser, 1, "processes (or Ray CPUs) over units of 8 scenes")
    parser.add_argument("--out", type=out_folder, default=None, help="write DIR/episodes.csv and DIR/summary.json")
    parser.add_argument(
        "--sc-rounds", type=positive_int, default=1, metavar="N",
        help="safety-critical: CAT with N rounds against the policy (default 1, the paper's protocol)",
    )  # fmt: skip
    parser.add_argument("--vru", action="store_true",
                        help="also the VRU setting: CAT-VRU (N=1) against the same rollout")  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument(
        "--videos", type=int, default=0, metavar="N",
        help="also render the first N episodes to OUT/videos/*.mp4 (needs --out; see python -m catbench render)",
    )  # fmt: skip
    parser.set_defaults(func=run)


def load_agent(policy: str | None, agent: str | None):
    """The agent to evaluate (`catbench.bench.evaluate.make_agent`)."""
    from catbench.bench.evaluate import make_agent

    return make_agent(policy, agent)


def run(args: argparse.Namespace) -> int:
    from catbench.bench.evaluate import eval_record, write_outputs
    from catbench.bench.reference_workload import matmul_reference_ms
    from catbench.scenario.default import resolve_bank

    if args.videos and not args.out:
        raise CatbenchError("--videos needs --out (the videos go to OUT/videos)")
    agent = load_agent(args.policy, args.agent)
    resolved = resolve_bank(args.bank, quiet=args.quiet)
    ids = resolved.bank.ids(args.split)
    if not ids:
        raise CatbenchError(f"--split {args.split}: no scenarios in {resolved.bank.path}")
    n = len(ids) if args.limit is None else min(args.limit, len(ids))
    bar = None
    if not args.quiet and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=n, desc="eval", unit="scene", leave=False)
    started = time.perf_counter()
    result = _evaluate(args, agent, resolved.bank, bar.update if bar is not None else None)
    wall_s = time.perf_counter() - started
    if bar is not None:
        bar.close()
    record = eval_record(result, resolved, args.seed, args.split, n, policy=args.policy, agent=args.agent,
                         sc_rounds=args.sc_rounds)  # fmt: skip
    if args.out:
        write_outputs(result, args.out, record)
        if args.videos > 0:
            from catbench.render.results import render_results

            for r in render_results(args.out, args.videos, resolved.bank, progress=not args.quiet):
                where = r.path if r.path is not None else "skipped"
                print(f"video {r.scenario_id} {r.method}: {where}" + (f" ({r.problem})" if r.problem else ""),
                      file=sys.stderr)  # fmt: skip
    timing = {"wall_s": wall_s, "s_per_scene": wall_s / n, "reference_matmul_ms": matmul_reference_ms()}
    timing["ratio_to_reference"] = timing["wall_s"] * 1e3 / timing["reference_matmul_ms"]
    if args.json:
        from catbench.bench.generation import nan_to_none

        print_json(nan_to_none({**record, "timing": timing}))
    else:
        print(fit_width(summary_text(resolved, result.summary, n, wall_s, timing)))
    return 0


def _evaluate(args: argparse.Namespace, agent, bank, progress):
    """`evaluate` in this process, or with --executor ray / --workers W `evaluate_units` (the same episodes), whose
    finished units go to OUT (resumed by a rerun) or, without --out, to a temporary folder."""
    import dataclasses
    import tempfile

    from catbench.bench.evaluate import evaluate, evaluate_units

    executor = executor_from(args)
    if executor.kind == "local" and executor.workers == 1:
        return evaluate(agent, bank, args.split, seed=args.seed, limit=args.limit, progress=progress,
                        sc_rounds=args.sc_rounds, vru=args.vru)  # fmt: skip
    with tempfile.TemporaryDirectory(prefix="catbench-eval-") as scratch:
        result = evaluate_units(args.policy, args.agent, bank, args.split, executor, args.out or scratch,
                                seed=args.seed, limit=args.limit, sc_rounds=args.sc_rounds, vru=args.vru,
                                progress=progress)  # fmt: skip
        # Without --out the units file is about to go: the episodes are read into memory before it does.
        return result if args.out else dataclasses.replace(result, episodes=tuple(result.episodes))


def _figure(figure: dict) -> str:
    """A rate or mean in per cent with its 95 % interval, as the tables print them: `17.3 % [11, 26]`."""
    value, (low, high) = figure["value"], figure["ci95"]
    if value is None or value != value:
        return "–"
    interval = f" [{100 * low:.0f}, {100 * high:.0f}]" if low == low and high == high else ""
    return f"{100 * value:.1f} %{interval}"


def summary_text(resolved, summary: dict, n: int, wall_s: float, timing: dict) -> str:
    """The plain printout: per setting the figures with their 95 % intervals, then the wall time beside the
    machine's reference workload (what docs/measured.md compares machines by)."""
    lines = [f"bank: {resolved.describe()}"]
    for setting, s in summary.items():
        lines.append(
            f"{setting}: {s['n']} episodes, route completion {_figure(s['route_completion'])}, crash rate "
            f"{_figure(s['crash_rate'])}, out of road {_figure(s['out_of_road_rate'])}, success "
            f"{_figure(s['success_rate'])}, speed {s['mean_speed']:.1f} m/s (logged {s['logged_mean_speed']:.1f})"
        )
        if "attack_landed_rate" in s:
            lines.append(
                f"  attack landed on {_figure(s['attack_landed_rate'])} of scenes; crash rate where it landed "
                f"{_figure(s['crash_rate_landed'])}, where it fell back {_figure(s['crash_rate_fallback'])}"
            )
    lines.append("[low, high]: 95 % intervals (Wilson for rates, normal for route completion)")
    lines.append(
        f"{n} scenes in {wall_s:.1f} s ({1e3 * timing['s_per_scene']:.0f} ms per scene; this machine's speed in the "
        f"same run: a fixed chain of ten 256 x 256 matrix products took {timing['reference_matmul_ms']:.2f} ms, the "
        "reference docs/measured.md compares machines by)"
    )
    return "\n".join(lines)

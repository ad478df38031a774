"""`python -m catbench bench cli-help`: wall time of every command's `--help`, beside `python -c pass` in the same run.

Each command line runs in a fresh interpreter (as a user types it), `--repeats` times, alternating with the
reference; the median of each is printed with the budget (0.5 s), so a busy machine shows as a slow reference
rather than as slow commands.
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import time

from catbench.cli.common import positive_int, print_json

BUDGET_S = 0.5
"""What a `--help` may take on the project's two-core machine."""


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "cli-help",
        help="wall time of every command's --help in a fresh interpreter, beside `python -c pass` (budget 0.5 s)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--repeats", type=positive_int, default=5, help="runs of each command line (default 5)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    parser.set_defaults(func=run)


def help_command_lines() -> list[list[str]]:
    """`--help` alone, then every command's and every bench target's."""
    from catbench.cli import command_modules
    from catbench.cli.cmd_bench import target_modules

    lines = [["--help"]] + [[name, "--help"] for name in command_modules()]
    return lines + [["bench", target, "--help"] for target in target_modules()]


def _wall_s(argv: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def measure(repeats: int) -> dict[str, object]:
    """Median seconds per command line and of the reference, the runs interleaved."""
    lines = help_command_lines()
    reference: list[float] = []
    times: dict[str, list[float]] = {" ".join(line): [] for line in lines}
    for _ in range(repeats):
        for line in lines:
            reference.append(_wall_s([sys.executable, "-c", "pass"]))
            times[" ".join(line)].append(_wall_s([sys.executable, "-m", "catbench", *line]))
    medians = {name: statistics.median(values) for name, values in times.items()}
    return {
        "reference_python_c_pass_s": statistics.median(reference),
        "help_s": medians,
        "budget_s": BUDGET_S,
        "over_budget": sorted(name for name, value in medians.items() if value > BUDGET_S),
        "repeats": repeats,
    }


def run(args: argparse.Namespace) -> int:
    import os

    from catbench import kernels
    from catbench.io import git_sha

    record = measure(args.repeats) | {"cpu": kernels.cpu_name(), "cores": os.cpu_count(), "git_sha": git_sha()}
    if args.json:
        print_json(record)
        return 0
    print(f"| python -m catbench ... | median s (of {args.repeats}) |\n|---|---|")
    for name, value in record["help_s"].items():
        print(f"| {name} | {value:.2f}{' (over budget)' if value > BUDGET_S else ''} |")
    over = ", ".join(record["over_budget"]) or "none"
    print(f"\nreference `python -c pass`: {record['reference_python_c_pass_s']:.2f} s; budget {BUDGET_S} s; over "
          f"budget: {over}; {record['cpu']}, {record['cores']} cores")  # fmt: skip
    return 0

"""`python -m catbench bench cli-help`: wall time of every command's `--help`, beside `python -c pass` in the same run.

Each command line runs in a fresh interpreter (as a user types it), `--repeats` times, alternating with the
reference; the median wall time of each is printed with the budget (0.5 s), and the median CPU time (user + system)
of the child: on a busy machine the wall time grows with the load while the CPU time stays near what a quiet machine
takes, and the reference shows how busy it was.
"""

from __future__ import annotations

import argparse
import resource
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


def _timed(argv: list[str]) -> tuple[float, float]:
    """(wall seconds, the child's user + system CPU seconds) of one run."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, check=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def measure(repeats: int) -> dict[str, object]:
    """Median wall and CPU seconds per command line and of the reference, the runs interleaved."""
    lines = help_command_lines()
    reference: list[float] = []
    wall: dict[str, list[float]] = {" ".join(line): [] for line in lines}
    cpu: dict[str, list[float]] = {name: [] for name in wall}
    for _ in range(repeats):
        for line in lines:
            reference.append(_timed([sys.executable, "-c", "pass"])[0])
            w, c = _timed([sys.executable, "-m", "catbench", *line])
            wall[" ".join(line)].append(w)
            cpu[" ".join(line)].append(c)
    medians = {name: statistics.median(values) for name, values in wall.items()}
    return {
        "reference_python_c_pass_s": statistics.median(reference),
        "help_s": medians,
        "help_cpu_s": {name: statistics.median(values) for name, values in cpu.items()},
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
    print(f"| python -m catbench ... | wall s (median of {args.repeats}) | CPU s |\n|---|---|---|")
    for name, value in record["help_s"].items():
        over = " (over budget)" if value > BUDGET_S else ""
        print(f"| {name} | {value:.2f}{over} | {record['help_cpu_s'][name]:.2f} |")
    over = ", ".join(record["over_budget"]) or "none"
    print(f"\nreference `python -c pass`: {record['reference_python_c_pass_s']:.2f} s; budget {BUDGET_S} s; over "
          f"budget: {over}; {record['cpu']}, {record['cores']} cores")  # fmt: skip
    return 0

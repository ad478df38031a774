"""`python -m catbench scenarios {import,info,synth}`: build and inspect scenario banks."""

from __future__ import annotations

import argparse
import os
import sys
import time

from catbench.cli.common import (
    add_bank,
    add_executor,
    add_seed,
    add_workers,
    bank_source,
    executor_from,
    out_folder,
    positive_int,
    print_json,
)
from catbench.constants import DEFAULT_TEST_FRACTION, N_FRAMES, SCENARIOS_ENV_VAR
from catbench.errors import CatbenchError
from catbench.scenario.bank import SHARD_SIZE, Bank

SHOWN_SKIPPED = 10


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser("scenarios", help="import, inspect or synthesise scenario banks")
    commands = parser.add_subparsers(dest="scenarios_command", required=True, metavar="SUBCOMMAND")

    imp = commands.add_parser(
        "import",
        help="import ScenarioNet/WOMD scene pickles (folder, dataset folder, .tar.xz/.tar.gz/.zip) into a bank",
        description="Import ScenarioNet / MetaDrive scene pickles into a bank; bad files are skipped and listed.",
    )
    imp.add_argument(
        "--src",
        default=os.environ.get(SCENARIOS_ENV_VAR),
        help="scene source: folder, ScenarioNet dataset folder, .pkl, .tar[.xz|.gz] or .zip "
        f"(default ${SCENARIOS_ENV_VAR})",
    )
    imp.add_argument(
        "--out", type=out_folder, required=True, help="bank folder to write (replaced atomically if it exists)"
    )
    imp.add_argument(
        "--test-fraction",
        type=float,
        default=DEFAULT_TEST_FRACTION,
        help=f"held-out fraction of the hash split (sources other than the CAT 500; default {DEFAULT_TEST_FRACTION})",
    )
    imp.add_argument(
        "--window-stride",
        type=int,
        default=None,
        help=f"frames between the starts of {N_FRAMES}-frame windows of longer scenes (default {N_FRAMES}: no overlap)",
    )
    imp.add_argument(
        "--split-rule",
        choices=("auto", "cat500", "hash"),
        default="auto",
        help="auto: cat500 for files 0.pkl..499.pkl (CAT's leak-free 399/98 split), else hash (default auto)",
    )
    imp.add_argument(
        "--allow-partial",
        action="store_true",
        help="import what an archive that ends early holds, or an incomplete CAT 500 set, with a warning (default: "
        "an error)",
    )
    imp.add_argument("--quiet", action="store_true", help="no progress bar")
    add_bank_format(imp)
    imp.set_defaults(func=run_import)

    info = commands.add_parser(
        "info", help="print a bank's size, splits, skipped files, duplicates, box repairs and map derivations"
    )
    info.add_argument("bank_arg", nargs="?", type=bank_source, default=None, metavar="BANK", help="the same as --bank")
    add_bank(info)
    info.add_argument("--json", action="store_true", help="print the record as JSON")
    info.set_defaults(func=run_info)

    synth = commands.add_parser("synth", help="build a synthetic bank (five road layouts, deterministic per seed)")
    synth.add_argument("--out", type=out_folder, required=True, help="bank folder to write")
    synth.add_argument("--n", type=positive_int, default=40, help="number of scenarios (default 40)")
    synth.add_argument("--test-fraction", type=float, default=DEFAULT_TEST_FRACTION,
                       help=f"held-out fraction of the hash split (default {DEFAULT_TEST_FRACTION})")  # fmt: skip
    add_seed(synth)
    add_bank_format(synth)
    synth.set_defaults(func=run_synth)


def add_bank_format(parser: argparse.ArgumentParser) -> None:
    """`--format`, `--shard-size`, `--executor`, `--address`, `--workers`: how a bank is written, and where."""
    parser.add_argument("--format", choices=("folder", "sharded"), default=None,
                        help="folder: one .npz per scenario; sharded: tar shards and an index (docs/banks.md; default "
                        "folder, sharded with --executor ray)")  # fmt: skip
    parser.add_argument("--shard-size", type=positive_int, default=SHARD_SIZE,
                        help=f"scenes per shard of a sharded bank (default {SHARD_SIZE})")  # fmt: skip
    add_executor(parser)
    add_workers(parser, 1, "processes (or Ray CPUs) writing shards")


def _shard_size(args: argparse.Namespace) -> int | None:
    """The shard size, None for a folder bank; the Ray executor writes shards (its workers write one each)."""
    fmt = args.format or ("sharded" if args.executor == "ray" else "folder")
    if fmt == "folder" and (args.executor == "ray" or args.workers > 1):
        raise CatbenchError("--format folder: written by this process; --executor ray and --workers need --format "
                            "sharded")  # fmt: skip
    return args.shard_size if fmt == "sharded" else None


def _summary(bank: Bank) -> str:
    info = bank.info()
    splits = info["splits"]
    lines = [
        f"bank {bank.path}: {info['n_scenarios']} scenarios (train {splits['train']}, test {splits['test']}), "
        f"split rule {bank.manifest.get('split_rule', '?')}, sha256 {info['sha256']}"
        + (f", {info['n_shards']} shards" if bank.sharded else ""),
        f"  source: {info['source']}",
        f"  skipped: {len(info['skipped'])}, duplicate scene ids: {len(info['duplicates'])}, "
        f"box repairs: {len(info['repairs'])} (scenarios info --json lists them)",
    ]
    if info["derived"]:
        lines.append(_derived_line(info["derived"]))
    return "\n".join(lines + skipped_lines(info))


def skipped_lines(info: dict) -> list[str]:
    """Each skipped file with its reason (the first `SHOWN_SKIPPED`) and each duplicate scene id, indented: where
    a count of skipped files is printed (`scenarios info`, `run`), so is what was skipped and why."""
    lines = [f"    skipped {s['file']}: {s['reason']}" for s in info["skipped"][:SHOWN_SKIPPED]]
    if len(info["skipped"]) > SHOWN_SKIPPED:
        lines.append(f"    ... {len(info['skipped']) - SHOWN_SKIPPED} more (scenarios info --json lists all)")
    return lines + [f"    duplicate {d['scene_id']}: {', '.join(d['files'])} (kept {d['kept']})"
                    for d in info["duplicates"]]  # fmt: skip


def _derived_line(derived: list[dict]) -> str:
    """What the importer derived where the source's maps lack it, counted per action (scenarios)."""
    scenarios = {d["scenario_id"] for d in derived}
    actions: dict[str, int] = {}
    for d in derived:
        actions[d["action"]] = actions.get(d["action"], 0) + 1
    counts = ", ".join(f"{action} {n}" for action, n in actions.items())
    plural = "" if len(scenarios) == 1 else "s"
    return (
        f"  map derivations: {len(derived)} in {len(scenarios)} scenario{plural} where the source has none "
        f"({counts}; docs/other_sources.md; scenarios info --json lists them)"
    )


def run_import(args: argparse.Namespace) -> int:
    from catbench.scenario.importer import import_scenes

    if not args.src:
        raise CatbenchError(f"no scene source: pass --src PATH or set ${SCENARIOS_ENV_VAR}")
    start = time.perf_counter()
    out = import_scenes(
        args.src,
        args.out,
        test_fraction=args.test_fraction,
        window_stride=args.window_stride,
        progress=not args.quiet and sys.stderr.isatty(),
        split_rule=args.split_rule,
        allow_partial=args.allow_partial,
        shard_size=_shard_size(args),
        executor=executor_from(args),
    )
    for note in Bank(out).manifest.get("partial") or []:
        print(f"warning: {note}", file=sys.stderr)
    print(_summary(Bank(out)))
    print(f"  imported in {time.perf_counter() - start:.1f} s")
    return 0


def run_info(args: argparse.Namespace) -> int:
    """Any bank a command accepts: a bank folder, scenes to import (an archive: imported once into the cache),
    `$CATBENCH_SCENARIOS`, else the synthetic bank."""
    from catbench.scenario.default import resolve_bank

    if args.bank_arg and args.bank:
        raise CatbenchError("scenarios info: give the bank as BANK or as --bank, not both")
    bank = resolve_bank(args.bank_arg or args.bank, quiet=True).bank
    if args.json:
        print_json(bank.info())
    else:
        print(_summary(bank))
    return 0


def run_synth(args: argparse.Namespace) -> int:
    from catbench.scenario.synth import build_synthetic_bank

    if not 0.0 <= args.test_fraction <= 1.0:
        raise CatbenchError(f"--test-fraction: must be in [0, 1], got {args.test_fraction}")
    shard_size = _shard_size(args)
    out = build_synthetic_bank(args.out, n=args.n, seed=args.seed, test_fraction=args.test_fraction,
                               shard_size=shard_size, executor=executor_from(args) if shard_size else None)  # fmt: skip
    print(_summary(Bank(out)))
    return 0

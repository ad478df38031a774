"""`python -m catbench leaderboard ACTION`: build, check, re-run and publish leaderboard submissions.

    leaderboard submit --results DIR --name NAME [--track T]   # a submission per method from benchmark output
    leaderboard validate FILE...                               # every problem with its JSON path; exit 1 if any
    leaderboard verify FILE [--limit N] [--write]              # re-run the entry, compare episode by episode
    leaderboard reverify [--full] [--write]                    # the project's re-run of every entry: the status
    leaderboard export-actor --policy ZIP --out ZIP            # a TD3 policy's actor alone (what eval loads)
    leaderboard render                                         # leaderboard/README.md and index.html
    leaderboard cross --limit N                                # every generator vs every policy submission

Banks: `--bank` (repeatable) or `$CATBENCH_SCENARIOS`, else the built-in synthetic bank; a submission is checked
against the bank its `benchmark.bank_sha256` names. See `catbench.leaderboard` and docs/leaderboard.md.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from catbench.cli.common import add_seed, bank_source
from catbench.errors import CatbenchError


def _add_banks(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--bank", action="append", type=bank_source, default=[], metavar="PATH",
        help="bank(s) the submissions ran on (repeatable); default: $CATBENCH_SCENARIOS, else the synthetic bank",
    )  # fmt: skip


DEFAULT_ROOT = Path(__file__).resolve().parents[2] / "leaderboard"
"""The checkout's `leaderboard/` folder (`catbench.leaderboard.board.default_root`), without importing the board
(pandas, SciPy) for `--help`."""


def _add_root(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--root", type=Path, default=DEFAULT_ROOT, help="the leaderboard folder (default: %(default)s)")


def _positive(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "leaderboard", help="leaderboard submissions: submit, validate, verify, render, cross",
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    actions = parser.add_subparsers(dest="action", required=True, metavar="ACTION")

    p = actions.add_parser("submit", help="build submissions from a benchmark output folder")
    p.add_argument(
        "--results",
        type=Path,
        action="append",
        required=True,
        help="output folder of bench generation, of bench training, or of eval (repeat: one folder per seed)",
    )
    p.add_argument("--name", required=True, help="submission name; {method} / {pipeline} is replaced by each method's "
                   "/ pipeline's name")
    p.add_argument("--track", choices=("generator", "policy"), default=None, help="default: from the folder")
    p.add_argument("--method", default=None, metavar="NAME", help="submit only this method of a bench generation "
                   "folder (a pipeline of a bench training one); default: each")  # fmt: skip
    p.add_argument("--description", default=None, help="default: the method's label")
    p.add_argument("--authors", default="", help="comma-separated")
    p.add_argument("--url", default=None)
    _add_root(p)
    p.add_argument("--out", type=Path, default=None, help="folder for the files (default ROOT/submissions/TRACK)")
    p.add_argument("--force", action="store_true", help="overwrite an existing entry of the same name")
    p.add_argument("--no-rerun", action="store_true", help="write without re-running the entry in full first (only "
                   "when `leaderboard reverify --full` follows, as in scripts/refresh_leaderboard.sh)")
    p.add_argument("--workers", type=_positive, default=1, help="processes for the re-run (default 1)")
    _add_banks(p)
    p.set_defaults(func=_submit)

    p = actions.add_parser("validate", help="check submission files; prints every problem with its JSON path")
    p.add_argument("files", nargs="+", type=Path, metavar="FILE")
    p.add_argument("--max-mb", type=_positive, default=50, help="refuse larger files (default %(default)s MB)")
    _add_banks(p)
    p.set_defaults(func=_validate)

    p = actions.add_parser("export-actor", help="write a TD3 policy's actor alone: what eval and verify load")
    p.add_argument("--policy", type=Path, required=True, help="an SB3 TD3 .zip (train's OUT/policy.zip)")
    p.add_argument("--out", type=Path, required=True, help="the actor-only .zip to write")
    p.set_defaults(func=_export_actor)

    p = actions.add_parser("verify", help="re-run a submission and compare its episodes one by one")
    p.add_argument("file", type=Path, metavar="FILE")
    p.add_argument("--limit", type=_positive, default=None, help="re-run only the first N scenes")
    p.add_argument("--write", action="store_true", help="mark the file verified when the re-run agrees (the record "
                   "states the scenes and seeds re-run)")
    p.add_argument("--workers", type=_positive, default=1, help="processes (default 1)")
    _add_banks(p)
    p.set_defaults(func=_verify)

    p = actions.add_parser("reverify", help="re-run every entry (generators in full, policy seeds on a fresh audit "
                           "sample): the status the board shows; exit 1 naming each entry that disagrees")
    _add_root(p)
    _add_banks(p)
    p.add_argument("--audit-fraction", type=float, default=None, metavar="F",
                   help="share of scenes each policy seed re-runs (default 0.25)")  # fmt: skip
    p.add_argument("--audit-seed", type=int, default=None, metavar="S",
                   help="reproduce an earlier run's audit draw (default: fresh randomness, printed)")  # fmt: skip
    p.add_argument("--full", action="store_true", help="re-run every scene of every policy seed")
    p.add_argument("--workers", type=_positive, default=1, help="processes for the generator re-runs (default 1)")
    p.add_argument("--write", action="store_true", help="mark agreeing entries verified in their files and write "
                   "ROOT/status.json (the board's statuses); from a clean checkout")
    p.set_defaults(func=_reverify)

    p = actions.add_parser("render", help="rebuild ROOT/README.md and ROOT/index.html from the submissions")
    _add_root(p)
    _add_banks(p)
    p.add_argument("--check", action="store_true", help="only report whether the files are up to date (exit 1 if not)")
    p.set_defaults(func=_render)

    p = actions.add_parser("cross", help="every generator submission against every policy submission's agent")
    _add_root(p)
    _add_banks(p)
    add_seed(p)
    p.add_argument("--limit", type=_positive, default=None, help="the first N scenes of the split (default: all)")
    p.set_defaults(func=_cross)


def resolve_banks(paths: list[str]):
    """The named banks and the default one (`$CATBENCH_SCENARIOS`, else the synthetic bank), each checked against its
    manifest: the board holds entries of several banks, and the synthetic ones need no data to check."""
    from catbench.leaderboard.checks import bank_problems
    from catbench.scenario.default import resolve_bank

    banks = [resolve_bank(p, quiet=True).bank for p in [*paths, None]]
    first: dict[str, object] = {}
    for bank in banks:  # the first of each sha256, in the order named
        first.setdefault(bank.sha256, bank)
    banks = list(first.values())
    problems = [msg for bank in banks for msg in bank_problems(bank)]
    if problems:
        raise CatbenchError("; ".join(problems))
    return banks


def _submit(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from catbench.leaderboard.checks import schema_problems
    from catbench.leaderboard.policy import is_sweep_output, policy_submission, sweep_submissions
    from catbench.leaderboard.submit import detect_track, generator_submissions

    tracks = {detect_track(r) for r in args.results}
    track = args.track or next(iter(tracks))
    if tracks != {track}:
        raise CatbenchError(f"--results: not all {track} output ({', '.join(map(str, args.results))})")
    fields = {"description": args.description, "url": args.url,
              "authors": [a.strip() for a in args.authors.split(",") if a.strip()]}  # fmt: skip
    try:
        if track == "generator":
            if len(args.results) > 1:
                raise ValueError("--results: give one bench generation folder")
            subs = generator_submissions(args.results[0], args.name, fields, args.method)
        elif any(is_sweep_output(r) for r in args.results):
            if len(args.results) > 1:
                raise ValueError("--results: give one bench training folder")
            subs = sweep_submissions(args.results[0], args.name, fields, args.method)
        elif args.method is not None:
            raise ValueError("--method: an eval folder holds one policy (give --method with bench generation or "
                             "bench training output)")  # fmt: skip
        else:
            subs = [policy_submission(args.results, args.name, fields)]
    except ValidationError as err:  # a --description or --authors that is not plain text
        print(f"error: {'; '.join(str(p) for p in schema_problems(err))}", file=sys.stderr)
        return 2
    except ValueError as err:
        print(f"error: {err}", file=sys.stderr)
        return 2
    out = args.out or args.root / "submissions" / track
    banks = resolve_banks(args.bank)
    for sub in subs:
        print(f"wrote {_write_checked(sub, out, banks, args.force, None if args.no_rerun else args.workers)}")
    return 0


def _rerun_before_writing(sub, banks, workers: int) -> None:
    """Re-run a new entry in full (`leaderboard reverify`'s code) in a scratch folder; refuse it unless it agrees."""
    import tempfile

    import numpy as np

    from catbench.leaderboard.board import write_submission
    from catbench.leaderboard.reverify import reverify_entry

    with tempfile.TemporaryDirectory(prefix="catbench-submit-") as tmp:
        path = write_submission(sub, Path(tmp))
        result = reverify_entry(path, banks, None, np.random.default_rng(0), workers)
    print(result.line(), file=sys.stderr)
    if result.status in ("DISAGREES", "INVALID"):
        raise CatbenchError(f"{sub.method.name}: not written: its re-run {result.status.lower()} "
                            f"({'; '.join(result.problems[:3]) or 'no episode'})")  # fmt: skip


def _write_checked(sub, folder: Path, banks, force: bool, rerun_workers: int | None = None) -> Path:
    """Write a submission only when it validates, would not replace an entry unasked (`--force`) and, unless
    `rerun_workers` is None, agrees with its re-run in full."""
    from catbench.leaderboard.board import write_submission
    from catbench.leaderboard.checks import capped, check_submission

    path = folder / f"{sub.method.name}.json"
    if path.exists() and not force:
        raise CatbenchError(f"{path} exists (status {_status(path)}); pass --force to overwrite it")
    problems = check_submission(sub, banks, path)
    if len(problems) == 1:
        raise CatbenchError(f"{path}: not written: {problems[0]}")
    if problems:
        raise CatbenchError(f"{path}: not written, it would not validate:\n" + "\n".join(capped(problems)))
    if rerun_workers is not None:
        _rerun_before_writing(sub, banks, rerun_workers)
    return write_submission(sub, folder)


def _status(path: Path) -> str:
    import json

    try:
        return str(json.loads(path.read_text()).get("status"))
    except (OSError, ValueError, AttributeError):
        return "unreadable"


def _validate(args: argparse.Namespace) -> int:
    from catbench.leaderboard.checks import capped, check_file

    banks = resolve_banks(args.bank)
    bad, unreadable = 0, 0
    for path in args.files:
        try:
            _, problems = check_file(path, banks, max_bytes=args.max_mb * 1_000_000)
        except CatbenchError as err:
            print(f"error: {err}", file=sys.stderr)
            unreadable += 1
            continue
        for line in capped(problems):
            print(f"{path}: {line}")
        bad += bool(problems)
        if not problems:
            print(f"{path}: ok")
    if bad or unreadable:
        print(f"{bad + unreadable} of {len(args.files)} file(s) invalid", file=sys.stderr)
    return 2 if unreadable else (1 if bad else 0)


def _export_actor(args: argparse.Namespace) -> int:
    from catbench.agents.rl import export_actor
    from catbench.leaderboard.trust import file_sha256

    try:
        path = export_actor(args.policy, args.out)
    except FileNotFoundError as err:
        raise CatbenchError(f"--policy: {err}") from None
    print(f"wrote {path} ({path.stat().st_size / 1e6:.2f} MB, sha256 {file_sha256(path)})")
    return 0


def _reverify(args: argparse.Namespace) -> int:
    from catbench.leaderboard.reverify import (
        AUDIT_FRACTION,
        catch_probability,
        draw_seed,
        reverify,
        status_record,
        write_records,
        write_status,
    )

    fraction = None if args.full else (AUDIT_FRACTION if args.audit_fraction is None else args.audit_fraction)
    if fraction is not None and not 0 < fraction <= 1:
        raise CatbenchError(f"--audit-fraction: must be in (0, 1], got {fraction}")
    seed = draw_seed(args.audit_seed)
    banks = resolve_banks(args.bank)
    if fraction is None:
        print("reverify: generator entries and every policy seed in full")
    else:
        n = max(len(b.ids("test")) for b in banks)
        m = max(1, round(fraction * n))
        odds = ", ".join(f"{f} forged scenes {100 * catch_probability(n, m, f):.0f} %" for f in (1, 3, 5, 10))
        print(f"reverify: generator entries in full; each policy seed on {m} of {n} test scenes drawn with audit seed "
              f"{seed} (rerun with --audit-seed {seed}); a forged seed is caught per run with: {odds}")  # fmt: skip
    results = reverify(args.root, banks, fraction, seed, args.workers)
    bad = [r for r in results if r.status in ("DISAGREES", "INVALID")]
    episodes, identical = sum(r.n_episodes for r in results), sum(r.n_identical for r in results)
    seeds = sum(len(r.seeds_rerun) for r in results)
    print(f"reverify: {len(results)} entries, {seeds} seeds re-run, {identical} of {episodes} episodes identical; "
          f"{len(bad)} disagree{': ' + ', '.join(r.name for r in bad) if bad else ''}")  # fmt: skip
    if args.write:
        print(f"marked {write_records(results)} entries verified in their files")
        print(f"wrote {write_status(args.root, status_record(results, seed, fraction))}")
    return 1 if bad else 0


def _verify(args: argparse.Namespace) -> int:
    from catbench.leaderboard.verify import verify_file

    report = verify_file(args.file, resolve_banks(args.bank), limit=args.limit, workers=args.workers, write=args.write)
    print(report.text(), end="")
    return 0 if report.agrees else 1


def _render(args: argparse.Namespace) -> int:
    from catbench.leaderboard.board import render_board

    stale = render_board(args.root, resolve_banks(args.bank), check=args.check)
    for path in stale:
        print(f"{path}: {'out of date' if args.check else 'written'}")
    return 1 if args.check and stale else 0


def _cross(args: argparse.Namespace) -> int:
    from catbench.leaderboard.cross import run_cross

    matrix = run_cross(args.root, resolve_banks(args.bank), seed=args.seed, limit=args.limit)
    print(f"wrote {args.root / 'cross.json'}: {len(matrix.cells)} cell(s); rerun `leaderboard render`")
    return 0

"""`python -m catbench calibrate`: plausibility thresholds from the logged opponent futures of a bank.

Measures every scenario's logged opponent future (`catbench.adversary.plausibility.logged_plausibility`) on the
calibration split, picks thresholds that at least `--target` of them pass jointly, and prints them with the logs'
own feasible and off-road rates on both splits as JSON. The printed thresholds are what
`catbench.adversary.plausibility.THRESHOLDS` stores.
"""

from __future__ import annotations

import argparse
from dataclasses import asdict

from catbench.cli.common import add_bank, add_seed, add_split, print_json


def _fraction(text: str) -> float:
    """A joint pass rate in (0, 1]."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"must be in (0, 1], got {value}")
    return value


def register(subparsers: argparse._SubParsersAction) -> None:
    from catbench.adversary.plausibility import CALIBRATION_TARGET

    parser = subparsers.add_parser(
        "calibrate",
        help="plausibility thresholds that the logged opponent futures pass (JSON)",
        description=__doc__.splitlines()[0],
    )
    add_bank(parser)
    add_split(parser, default="train")
    parser.add_argument(
        "--target", type=_fraction, default=CALIBRATION_TARGET, help=f"joint pass rate (default {CALIBRATION_TARGET})"
    )
    add_seed(parser)  # the calibration draws nothing at random; taken for a uniform command line
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from catbench.adversary.plausibility import calibrate_thresholds, measure_logs, rates
    from catbench.bench.provenance import provenance
    from catbench.errors import CatbenchError
    from catbench.scenario.bank import SPLITS
    from catbench.scenario.default import resolve_bank

    resolved = resolve_bank(args.bank)
    measured = {split: measure_logs(resolved.bank.scenarios(split)) for split in SPLITS}
    records, _ = measured[args.split]
    if not records:
        raise CatbenchError(f"{resolved.bank.path}: no measurable logged opponent future in split {args.split!r}")
    thresholds, q, rate = calibrate_thresholds(records, args.target)
    print_json(
        {
            "bank": resolved.describe(),
            "calibration_split": args.split,
            "thresholds": asdict(thresholds),
            "quantile": q,
            "joint_pass_rate": rate,
            "logs": {
                split: {**rates(recs, thresholds), "skipped_short": skipped}
                for split, (recs, skipped) in measured.items()
            },
            **provenance(resolved, args.seed),
        }
    )
    return 0

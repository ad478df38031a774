"""`python -m catbench.adversary.calibrate --bank BANK`: plausibility thresholds from the logged opponent futures.

Measures every scenario's logged opponent future (`plausibility.logged_plausibility`) on the calibration split,
picks thresholds that >= 99 % of them pass jointly, and prints them with the logs' own feasible and off-road rates
on both splits as JSON. The printed thresholds are what `plausibility.THRESHOLDS` stores.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import asdict

from catbench.adversary.plausibility import CALIBRATION_TARGET, calibrate_thresholds, logged_plausibility, rates
from catbench.scenario.bank import SPLITS
from catbench.scenario.default import resolve_bank


def measure_logs(bank, split: str) -> tuple[list, int]:
    """Plausibility of every measurable logged opponent future of a split, and how many were too short."""
    records, skipped = [], 0
    for scenario in bank.scenarios(split):
        rec = logged_plausibility(scenario)
        if rec is None:
            skipped += 1
        else:
            records.append(rec)
    return records, skipped


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m catbench.adversary.calibrate", description=__doc__)
    parser.add_argument("--bank", default=None, help="bank folder or WOMD source (default: the configured bank)")
    parser.add_argument("--split", default="train", choices=SPLITS, help="calibration split (default train)")
    parser.add_argument("--target", type=float, default=CALIBRATION_TARGET, help="joint pass rate (default 0.99)")
    args = parser.parse_args(argv)
    resolved = resolve_bank(args.bank)
    measured = {split: measure_logs(resolved.bank, split) for split in SPLITS}
    records, _ = measured[args.split]
    thresholds, q, rate = calibrate_thresholds(records, args.target)
    out = {
        "bank": resolved.describe(),
        "bank_sha256": resolved.bank.sha256,
        "calibration_split": args.split,
        "thresholds": asdict(thresholds),
        "quantile": q,
        "joint_pass_rate": rate,
        "logs": {
            split: {**rates(recs, thresholds), "skipped_short": skipped} for split, (recs, skipped) in measured.items()
        },
    }
    json.dump(out, sys.stdout, indent=1)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

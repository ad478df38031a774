"""`verify`'s episode comparison: discrete outcomes exact, floats within a CPU's drift (`DRIFT_TOLERANCE`)."""

from __future__ import annotations

import pandas as pd

from catbench.leaderboard.common import compare

KEYS = ("scenario_id", "seed")
FIELDS = ("crash", "route_completion")


def _frame(rows: list[tuple[str, bool, float]]) -> pd.DataFrame:
    return pd.DataFrame([{"scenario_id": s, "seed": 0, "crash": c, "route_completion": r} for s, c, r in rows])


def test_float_drift_agrees_a_flipped_outcome_or_a_far_float_does_not():
    claimed = _frame([("a", False, 0.698446), ("b", True, 0.5), ("c", False, 0.9), ("d", False, 0.4), ("e", 0, 0.1)])
    rerun = _frame([("a", False, 0.697812), ("b", False, 0.5), ("c", False, 0.88), ("d", False, 0.400001)])
    differing, drifted = compare(claimed, rerun, KEYS, FIELDS)
    # a: 0.000634 apart (within 1 %) drifted; b: the crash flipped; c: 0.02 apart; d: within the print precision
    # (identical); e: only in the submission.
    assert [line.split(":")[0] for line in drifted] == ["a/0"]
    assert [line.split(":")[0] for line in differing] == ["b/0", "c/0", "e/0"]
    assert "only in the submission" in differing[-1]

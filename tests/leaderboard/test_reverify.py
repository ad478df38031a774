"""CI re-verification: every committed `verified` entry whose file changed since the commit that recorded its
current verification is re-run — in full on the synthetic bank, and on the first `WOMD_SCENES` scenes of the WOMD
split (which needs the WOMD scenes: under CI=true they must be there). An unchanged entry was re-run when it was
verified and its digest (checked by `validate`) ties the record to its content, so it is not re-run again."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest

from catbench.leaderboard.board import WOMD_BANK_SHA256, default_root
from catbench.leaderboard.verify import verify_file

ROOT = default_root()
REPO = ROOT.parent
WOMD_SCENES = 4
"""The fixed WOMD subset CI re-runs: the first 4 test scenes (about a minute per generator entry on 2 cores)."""


def _git(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "-C", str(REPO), *args], capture_output=True, text=True)


def changed_since_verified(path: Path) -> bool:
    """Whether the file differs from the last commit that holds its current verification digest (or no commit
    holds it yet)."""
    digest = json.loads(path.read_text())["verification"]["digest"]
    found = _git("log", "-1", "--format=%H", f"-S{digest}", "--", str(path)).stdout.strip()
    return not found or _git("diff", "--quiet", found, "--", str(path)).returncode != 0


def _to_reverify() -> list[Path]:
    if _git("rev-parse", "--git-dir").returncode != 0:
        return []
    paths = sorted((ROOT / "submissions").glob("*/*.json"))
    return [p for p in paths if '"status": "verified"' in p.read_text() and changed_since_verified(p)]


@pytest.mark.parametrize("path", _to_reverify(), ids=lambda p: p.name)
def test_a_changed_verified_entry_still_agrees(path, request):
    from catbench.scenario.default import synthetic_bank

    banks = [synthetic_bank(quiet=True).bank]
    womd = json.loads(path.read_text())["benchmark"]["bank_sha256"] == WOMD_BANK_SHA256
    if womd:
        banks.append(request.getfixturevalue("womd_bank"))
    report = verify_file(path, banks, limit=WOMD_SCENES if womd else None)
    assert report.agrees, report.text()


"""Provenance of a figure: which bank, seed, code version and commit produced it."""

from __future__ import annotations

import subprocess
from functools import cache
from pathlib import Path

from catbench import __version__
from catbench.scenario.default import ResolvedBank


@cache
def git_sha() -> str | None:
    """The commit of the catbench checkout, or None when it is not a git checkout (an installed wheel)."""
    try:
        out = subprocess.run(
            ["git", "-C", str(Path(__file__).resolve().parent), "rev-parse", "HEAD"],
            capture_output=True, text=True, timeout=5, check=True,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    sha = out.stdout.strip()
    return sha or None


def provenance(resolved: ResolvedBank, seed: int | None = None) -> dict[str, object]:
    """Keys that say where a result came from: `bank_kind`, `bank_sha256`, `seed`, `catbench_version`, `git_sha`."""
    record: dict[str, object] = {"bank_kind": resolved.kind, "bank_sha256": resolved.bank.sha256}
    if seed is not None:
        record["seed"] = seed
    record["catbench_version"] = __version__
    record["git_sha"] = git_sha()
    return record

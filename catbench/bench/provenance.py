"""Provenance of a figure: which bank, seed, code version and commit produced it."""

from __future__ import annotations

from catbench import __version__, kernels
from catbench.io import git_sha
from catbench.scenario.default import ResolvedBank


def provenance(resolved: ResolvedBank, seed: int | None = None) -> dict[str, object]:
    """Keys that say where a result came from: `bank_kind`, `bank_sha256`, `seed`, `catbench_version`, `git_sha` and
    `kernels` (`pinned-v1` or `native`, `catbench.kernels`: whether another CPU gives the same rows) and `cpu`."""
    record: dict[str, object] = {"bank_kind": resolved.kind, "bank_sha256": resolved.bank.sha256}
    if seed is not None:
        record["seed"] = seed
    record["catbench_version"] = __version__
    record["git_sha"] = git_sha()
    record["kernels"] = kernels.active()
    record["cpu"] = kernels.cpu_name()
    return record

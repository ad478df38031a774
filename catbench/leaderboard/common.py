"""What both leaderboard tracks share: the machine record, JSON reading, and the re-run comparison (`VerifyReport`,
episode by episode and per binary aggregate); `submit` / `verify` (generator track) and `policy` build on it."""

from __future__ import annotations

import json
import os
import platform
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from importlib import metadata
from pathlib import Path
from typing import Any

import pandas as pd

from catbench.bench.stats import wilson_interval
from catbench.errors import CatbenchError

MIN_IDENTICAL = 0.99
"""The share of a re-run's episodes that must be identical for it to agree (`catbench.leaderboard.verify`)."""
FLOAT_TOLERANCE = 1e-5
"""Two episode floats are the same within FLOAT_TOLERANCE * max(1, |value|): `episodes.csv` keeps 6 significant
digits and CPUs differ in the last one (route completion 0.951215 on an AMD EPYC, 0.951216 on an Intel Xeon; speed
ratio 1.31348 and 1.31347)."""
DRIFT_TOLERANCE = 0.01
"""An episode whose discrete outcomes (crash, success, flags, counts, ids) all agree and whose floats differ by at most
DRIFT_TOLERANCE * max(1, |value|) drifted, not differed: a closed-loop episode accumulates a CPU's last-bit float
differences (a policy trained on an AMD EPYC re-run on an Intel Xeon: route completion 0.698446 -> 0.697812 with
every outcome equal). Drifted episodes count as agreeing and are listed apart."""


def _version(package: str) -> str | None:
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()} ({os.cpu_count()} logical CPUs)"
    except OSError:
        pass
    return f"{platform.machine()} ({os.cpu_count()} logical CPUs)"


def environment() -> dict[str, Any]:
    """The software and machine this process runs on (catbench runs its benchmarks on the CPU: no GPU)."""
    return {
        "python": platform.python_version(),
        "torch": _version("torch"),
        "mujoco": _version("mujoco") or "unknown",
        "gymnasium": _version("gymnasium") or "unknown",
        "stable-baselines3": _version("stable-baselines3"),
        "os": platform.platform(),
        "cpu": _cpu_model(),
        "gpu": None,
    }


def utc_now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())


def read_json(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError:
        raise CatbenchError(f"{path}: missing (is --results a benchmark output folder?)") from None
    except json.JSONDecodeError as err:
        raise CatbenchError(f"{path}: invalid JSON ({err})") from None
    if not isinstance(data, dict):
        raise CatbenchError(f"{path}: expected a JSON object")
    return data


def pick(held: Sequence[str], only: str | None, what: str, results: Path) -> list[str]:
    """What `submit` turns into entries: everything a results folder holds (methods, pipelines), or the one
    `--method` names."""
    if only is None:
        return list(held)
    if only not in held:
        raise ValueError(f"--method: {results} holds no {what} {only!r} (it holds {', '.join(held)})")
    return [only]


@dataclass(frozen=True)
class Problem:
    """One thing wrong with a file: where (a JSON path, "$" the whole document) and what."""

    path: str
    message: str

    def __str__(self) -> str:
        return f"{self.path}: {self.message}"


@dataclass(frozen=True)
class AggregateCheck:
    name: str
    claimed: float
    rerun: float
    interval: tuple[float, float]

    @property
    def inside(self) -> bool:
        return self.interval[0] - 1e-12 <= self.rerun <= self.interval[1] + 1e-12


@dataclass
class VerifyReport:
    """What a re-run found: episodes compared and identical, the differing fields, the aggregate checks."""

    file: Path
    n_episodes: int
    n_identical: int
    differing: list[str] = field(default_factory=list)
    aggregates: list[AggregateCheck] = field(default_factory=list)
    elapsed_s: float = 0.0
    written: bool = False
    scenes: int = 0
    seeds: list[int] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    """What was not re-run or compared, and why (a seed whose policy file is not shipped; realism figures pooled
    over the split on a partial re-run)."""
    drifted: list[str] = field(default_factory=list)
    """Episodes that agree in every discrete outcome, their floats within `DRIFT_TOLERANCE` (counted identical)."""

    @property
    def agrees(self) -> bool:
        enough = self.n_episodes > 0 and self.n_identical >= MIN_IDENTICAL * self.n_episodes
        return enough and all(a.inside for a in self.aggregates)

    def text(self) -> str:
        lines = [f"{self.file}: {self.n_identical} of {self.n_episodes} episodes identical "
                 f"({100 * self.n_identical / max(self.n_episodes, 1):.1f} %; needed {100 * MIN_IDENTICAL:.0f} %), "
                 f"re-run in {self.elapsed_s:.1f} s"]  # fmt: skip
        lines += [f"  skipped: {s}" for s in self.skipped]
        lines += [f"  drifts (float only, counted identical): {d}" for d in self.drifted]
        lines += [f"  differs: {d}" for d in self.differing]
        for a in self.aggregates:
            mark = "inside" if a.inside else "OUTSIDE"
            lines.append(f"  {a.name}: re-run {a.rerun:.4f}, submitted {a.claimed:.4f} "
                         f"[{a.interval[0]:.4f}, {a.interval[1]:.4f}] {mark}")  # fmt: skip
        lines.append("agrees" + (" (file marked verified)" if self.written else "") if self.agrees else "DISAGREES")
        return "\n".join(lines) + "\n"


def _same(a: Any, b: Any, tolerance: float = FLOAT_TOLERANCE) -> bool:
    if isinstance(a, float) and isinstance(b, float) and abs(a - b) <= tolerance * max(1.0, abs(a), abs(b)):
        return True
    return bool(a == b) or (pd.isna(a) and pd.isna(b))


def compare(claimed: pd.DataFrame, rerun: pd.DataFrame, keys: Sequence[str],
            fields: Sequence[str]) -> tuple[list[str], list[str]]:  # fmt: skip
    """(one line per episode whose outcome fields differ or that one side lacks, one line per episode that only
    drifted: every differing field a float within `DRIFT_TOLERANCE`)."""
    joined = claimed.merge(rerun, on=list(keys), how="outer", suffixes=("", "_rerun"), indicator=True)
    differing, drifted = [], []
    for _, row in joined.iterrows():
        where = "/".join(str(row[k]) for k in keys)
        if row["_merge"] != "both":
            differing.append(f"{where}: only in the {'submission' if row['_merge'] == 'left_only' else 're-run'}")
            continue
        fields_off = [f for f in fields if not _same(row[f], row[f + "_rerun"])]
        if not fields_off:
            continue
        line = f"{where}: " + ", ".join(f"{f} {row[f]!r} -> {row[f + '_rerun']!r}" for f in fields_off)
        drift = all(_same(row[f], row[f + "_rerun"], DRIFT_TOLERANCE) for f in fields_off)
        (drifted if drift else differing).append(line)
    return differing, drifted


def rate_check(name: str, claimed: pd.Series, rerun: pd.Series) -> AggregateCheck:
    k, n = int(claimed.sum()), int(len(claimed))
    return AggregateCheck(name, k / n, float(rerun.mean()), wilson_interval(k, n))

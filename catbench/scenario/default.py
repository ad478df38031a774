"""Which bank a command uses when it is not told: the configured WOMD scenes, else the built-in synthetic bank.

Resolution order for `resolve_bank(arg)`:
1. `arg`, if given: a bank folder (has `manifest.json`) is used as it is; anything else is a source of
   ScenarioNet scenes (archive or folder) and is imported once into the cache.
2. `$CATBENCH_SCENARIOS`, treated the same way.
3. The synthetic bank (`SYNTHETIC_N` scenes, seed `SYNTHETIC_SEED`), built once into the cache.

The cache is `$CATBENCH_CACHE`, else `~/.cache/catbench`. Cached imports are keyed by the source's absolute path,
size and modification time and by the catbench version, so a changed source is imported again.

A source that holds less than it should (an archive that ends early, an incomplete CAT 500 set) is an error unless
partial sources are allowed (`allow_partial`, or the command line's `--allow-partial` through `ALLOW_PARTIAL`);
a partial bank is then cached apart, labelled "<kind>-partial", and opening it prints its notes as warnings.
"""

from __future__ import annotations

import hashlib
import os
import sys
from contextvars import ContextVar
from dataclasses import dataclass
from pathlib import Path

from catbench import __version__
from catbench.constants import SCENARIOS_ENV_VAR
from catbench.scenario.bank import MANIFEST, Bank
from catbench.scenario.types import ScenarioError

SYNTHETIC_N = 40
SYNTHETIC_SEED = 0

ALLOW_PARTIAL: ContextVar[bool] = ContextVar("ALLOW_PARTIAL", default=False)
"""Whether `resolve_bank` accepts partial sources when not told; `catbench.cli.main` sets it from --allow-partial,
so every command that opens a bank honours the flag."""


@dataclass(frozen=True)
class ResolvedBank:
    """A bank and a plain-words label of where it came from ("womd", "synthetic", or a path)."""

    bank: Bank
    kind: str
    origin: str

    def describe(self) -> str:
        return f"{self.kind} bank ({self.origin}, {len(self.bank)} scenarios, sha256 {self.bank.sha256[:12]})"


def cache_dir() -> Path:
    return Path(os.environ.get("CATBENCH_CACHE", Path.home() / ".cache" / "catbench"))


def _source_key(src: Path) -> str:
    stat = src.stat()
    text = f"{src.resolve()}|{stat.st_size}|{stat.st_mtime_ns}|{__version__}"
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _kind_of(bank: Bank) -> str:
    source = bank.source.lower()
    if source.startswith("synthetic"):
        return "synthetic"
    kind = "womd" if ("waymo" in source or "womd" in source) else "imported"
    return f"{kind}-partial" if bank.manifest.get("partial") else kind


def _opened(bank: Bank, origin: str) -> ResolvedBank:
    """The resolved bank; a partial one says why on stderr every time it is used, not only when imported."""
    for note in bank.manifest.get("partial") or []:
        print(f"warning: {note}", file=sys.stderr)
    return ResolvedBank(bank, _kind_of(bank), origin)


def bank_from_source(src: str | Path, quiet: bool = False, allow_partial: bool | None = None) -> ResolvedBank:
    """Open a bank folder, or import a source of scenes into the cache (once) and open that; a partial source is
    refused unless `allow_partial` (default `ALLOW_PARTIAL`)."""
    src = Path(src).expanduser()
    if not src.exists():
        raise ScenarioError(f"{src}: no such bank or scene source")
    if (src / MANIFEST).exists():
        return _opened(Bank(src), str(src))
    from catbench.scenario.importer import import_scenes

    allow = ALLOW_PARTIAL.get() if allow_partial is None else allow_partial
    out = cache_dir() / "banks" / f"import-{_source_key(src)}"
    if allow and not (out / MANIFEST).exists():
        out = out.with_name(f"{out.name}-partial")  # never where a run without the flag would take it as whole
    if not (out / MANIFEST).exists():
        import_scenes(src, out, progress=not quiet, allow_partial=allow)
    return _opened(Bank(out), str(src))


def synthetic_bank(quiet: bool = False) -> ResolvedBank:
    from catbench.scenario.synth import build_synthetic_bank

    out = cache_dir() / "banks" / f"synthetic-n{SYNTHETIC_N}-s{SYNTHETIC_SEED}-v{__version__}"
    if not (out / MANIFEST).exists():
        build_synthetic_bank(out, n=SYNTHETIC_N, seed=SYNTHETIC_SEED)
    return ResolvedBank(Bank(out), "synthetic", f"built-in, n={SYNTHETIC_N}, seed={SYNTHETIC_SEED}")


def resolve_bank(arg: str | Path | None = None, quiet: bool = False, allow_partial: bool | None = None) -> ResolvedBank:
    """The bank a command should use; see the module docstring for the order."""
    if arg:
        return bank_from_source(arg, quiet, allow_partial)
    env = os.environ.get(SCENARIOS_ENV_VAR)
    if env:
        return bank_from_source(env, quiet, allow_partial)
    return synthetic_bank(quiet)

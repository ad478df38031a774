"""The scenario bank on disk: one `.npz` per scenario plus `manifest.json`, written atomically.

Layout of a bank folder::

    manifest.json            # format, bank sha256, source, per-scenario rows, skipped, duplicates, repairs, derived
    scenarios/<file>.npz     # one scenario each, see `catbench.scenario.io`

The bank sha256 is the sha256 of the sorted lines "<scenario id> <split> <file sha256>", so it names the content
and the split, not the order in which files were written.
"""

from __future__ import annotations

import hashlib
import json
import re
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

from catbench import __version__
from catbench.io import atomic_dir
from catbench.scenario.io import load_scenario, scenario_bytes
from catbench.scenario.types import Scenario, ScenarioError

MANIFEST = "manifest.json"
BANK_FORMAT = "catbench-bank/1"
SPLITS = ("train", "test")


@dataclass(frozen=True)
class BankEntry:
    """One manifest row."""

    id: str
    source_scene_id: str
    source_file: str
    split: str
    n_agents: int
    sha256: str
    file: str


@dataclass
class BankReport:
    """What an import or a build skipped and de-duplicated, stored in the manifest beside the scenarios.

    Attributes:
      skipped: {"file", "reason"} per source item that produced no scenario.
      duplicates: {"scene_id", "files", "kept"} per source scene id seen in more than one file.
      repairs: {"scenario_id", "track_id", "field", "action", "detail", "file"} per box size the importer
        repaired (`catbench.scenario.importer.Converted`), so that no repair is silent.
      derived: {"scenario_id", "field", "action", "detail", "file"} per map field the importer derived where the
        source has none (road edges, lane widths, the lane graph: `catbench.scenario.importer.derive`).
    """

    skipped: list[dict[str, str]] = field(default_factory=list)
    duplicates: list[dict[str, object]] = field(default_factory=list)
    repairs: list[dict[str, object]] = field(default_factory=list)
    derived: list[dict[str, object]] = field(default_factory=list)


def safe_file_name(scenario_id: str) -> str:
    """A file name for a scenario id: ids keep letters, digits, '-', '_', '.', '@'; anything else becomes '_'."""
    return re.sub(r"[^A-Za-z0-9._@-]", "_", scenario_id) + ".npz"


def hash_split(scene_id: str, test_fraction: float) -> str:
    """ "test" when sha256(id) as a fraction of 2**64 is below `test_fraction`, else "train": stable, independent
    of the bank's size and order. The importer uses it for sources without their own split, the synthetic bank
    for every scene."""
    fraction = int.from_bytes(hashlib.sha256(scene_id.encode()).digest()[:8], "big") / 2.0**64
    return "test" if fraction < test_fraction else "train"


def bank_sha256(entries: Iterable[BankEntry]) -> str:
    lines = sorted(f"{e.id} {e.split} {e.sha256}" for e in entries)
    return hashlib.sha256("\n".join(lines).encode()).hexdigest()


def write_bank(
    items: Iterable[tuple[Scenario, str, str]],
    out: str | Path,
    source: str,
    report: BankReport | None = None,
    extra: dict[str, object] | None = None,
) -> Path:
    """Write `(scenario, split, source_file)` items as a bank at `out`, atomically.

    Scenarios are written into a temporary sibling folder that is renamed onto `out` only when everything
    is in place, so an interrupted write leaves the previous bank (or nothing), never half a bank. An existing
    bank at `out` is replaced. Scenario ids must be unique; splits must be in `SPLITS`.
    """
    out = Path(out).resolve()
    report = report or BankReport()
    with atomic_dir(out) as tmp:
        (tmp / "scenarios").mkdir()
        entries: list[BankEntry] = []
        seen: set[str] = set()
        files: set[str] = set()
        for scenario, split, source_file in items:
            if split not in SPLITS:
                raise ScenarioError(f"{scenario.scenario_id}: split {split!r} is not one of {SPLITS}")
            if scenario.scenario_id in seen:
                raise ScenarioError(f"{scenario.scenario_id}: duplicate scenario id in one bank")
            seen.add(scenario.scenario_id)
            name = safe_file_name(scenario.scenario_id)
            if name in files:
                raise ScenarioError(f"{scenario.scenario_id}: file name {name} collides with another id")
            files.add(name)
            blob = scenario_bytes(scenario)
            (tmp / "scenarios" / name).write_bytes(blob)
            entries.append(
                BankEntry(
                    id=scenario.scenario_id,
                    source_scene_id=scenario.source_scene_id,
                    source_file=source_file,
                    split=split,
                    n_agents=scenario.n_agents,
                    sha256=hashlib.sha256(blob).hexdigest(),
                    file=f"scenarios/{name}",
                )
            )
        manifest = {
            "format": BANK_FORMAT,
            "catbench_version": __version__,
            "source": source,
            "sha256": bank_sha256(entries),
            "n_scenarios": len(entries),
            "scenarios": [e.__dict__ for e in entries],
            "skipped": report.skipped,
            "duplicates": report.duplicates,
            "repairs": report.repairs,
            "derived": report.derived,
            **(extra or {}),
        }
        (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")
    return out


class Bank:
    """A read-only view of a bank folder: the manifest, scenarios by id, and splits.

    Scenarios are read lazily and checked against the manifest's sha256, so a file changed on disk is
    reported instead of silently used.
    """

    def __init__(self, path: str | Path):
        self.path = Path(path)
        manifest_path = self.path / MANIFEST
        try:
            self.manifest = json.loads(manifest_path.read_text())
        except FileNotFoundError:
            raise ScenarioError(f"{manifest_path}: not a catbench bank (no {MANIFEST})") from None
        except json.JSONDecodeError as err:
            raise ScenarioError(f"{manifest_path}: invalid JSON ({err})") from None
        if not isinstance(self.manifest, dict) or self.manifest.get("format") != BANK_FORMAT:
            raise ScenarioError(f"{manifest_path}: field 'format' must be {BANK_FORMAT!r}")
        try:
            self.entries = [BankEntry(**row) for row in self.manifest["scenarios"]]
        except (KeyError, TypeError) as err:
            raise ScenarioError(f"{manifest_path}: bad field 'scenarios' ({err})") from None
        self._by_id = {e.id: e for e in self.entries}

    @property
    def sha256(self) -> str:
        return str(self.manifest["sha256"])

    @property
    def source(self) -> str:
        return str(self.manifest.get("source", ""))

    def __len__(self) -> int:
        return len(self.entries)

    def ids(self, split: str | None = None) -> list[str]:
        """Scenario ids in manifest order, optionally of one split ("train" / "test")."""
        if split is not None and split not in SPLITS:
            raise ScenarioError(f"split {split!r} is not one of {SPLITS}")
        return [e.id for e in self.entries if split is None or e.split == split]

    def entry(self, scenario_id: str) -> BankEntry:
        try:
            return self._by_id[scenario_id]
        except KeyError:
            raise ScenarioError(f"{self.path}: unknown scenario id {scenario_id!r}") from None

    def load(self, scenario_id: str) -> Scenario:
        entry = self.entry(scenario_id)
        path = self.path / entry.file
        try:
            blob = path.read_bytes()
        except FileNotFoundError:
            raise ScenarioError(f"{path}: scenario file listed in the manifest is missing") from None
        if hashlib.sha256(blob).hexdigest() != entry.sha256:
            raise ScenarioError(f"{path}: sha256 differs from the manifest (file changed or corrupt)")
        return load_scenario(path)

    def scenarios(self, split: str | None = None) -> Iterator[Scenario]:
        for scenario_id in self.ids(split):
            yield self.load(scenario_id)

    def info(self) -> dict[str, object]:
        """The `scenarios info --json` record."""
        return {
            "n_scenarios": len(self.entries),
            "splits": {s: sum(e.split == s for e in self.entries) for s in SPLITS},
            "skipped": self.manifest.get("skipped", []),
            "duplicates": self.manifest.get("duplicates", []),
            "repairs": self.manifest.get("repairs", []),
            "derived": self.manifest.get("derived", []),
            "sha256": self.sha256,
            "source": self.source,
        }

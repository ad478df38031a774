"""The scenario bank on disk, written atomically, in one of two formats (both read by `Bank`).

Folder bank (`catbench-bank/1`)::

    manifest.json            # format, bank sha256, source, per-scenario rows, skipped, duplicates, repairs, derived
    scenarios/<file>.npz     # one scenario each, see `catbench.scenario.io`

Sharded bank (`catbench-bank/2`, for banks of 10^4 to 10^6 scenes; docs/banks.md says why tar shards)::

    manifest.json            # as above, less the per-scenario rows: the shards (file, scenes, bytes, sha256)
    index.npz                # the per-scenario rows as columns, plus each scenario's shard, offset and size
    shards/<unit>.tar        # the same `.npz` bytes as tar members `scenarios/<file>.npz`, read by offset

The bank sha256 is the sha256 of the sorted lines "<scenario id> <split> <file sha256>", so it names the content
and the split, not the order in which files were written nor the format: a bank written in shards has the sha256
of the same bank written as a folder, and `tar xf` of its shards gives that folder's `scenarios/`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import re
import tarfile
import zipfile
from collections import Counter
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from catbench import __version__
from catbench.io import atomic_dir, file_sha256
from catbench.scenario.io import scenario_bytes, scenario_from_bytes
from catbench.scenario.types import Scenario, ScenarioError

MANIFEST = "manifest.json"
BANK_FORMAT = "catbench-bank/1"
SHARDED_FORMAT = "catbench-bank/2"
FORMATS = {"folder": BANK_FORMAT, "sharded": SHARDED_FORMAT}
INDEX = "index.npz"
SHARD_SIZE = 256
"""Scenes per shard when a sharded bank is written: ~25 MB shards of WOMD scenes (~100 KB each)."""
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


@dataclass(frozen=True)
class Stored:
    """Where a written scenario's bytes are: its manifest row, and for a sharded bank its shard, offset and size."""

    entry: BankEntry
    shard: int = -1
    offset: int = -1
    size: int = -1


def shard_name(unit: int) -> str:
    return f"shards/{unit:06d}.tar"


def _entry(scenario: Scenario, split: str, source_file: str, blob: bytes) -> BankEntry:
    if split not in SPLITS:
        raise ScenarioError(f"{scenario.scenario_id}: split {split!r} is not one of {SPLITS}")
    return BankEntry(id=scenario.scenario_id, source_scene_id=scenario.source_scene_id, source_file=source_file,
                     split=split, n_agents=scenario.n_agents, sha256=hashlib.sha256(blob).hexdigest(),
                     file=f"scenarios/{safe_file_name(scenario.scenario_id)}")  # fmt: skip


def write_unit(items: Iterable[tuple[Scenario, str, str]], folder: Path, unit: int | None) -> list[Stored]:
    """Write `(scenario, split, source_file)` items into a bank being built at `folder`: one file each
    (`unit` None, a folder bank) or all into shard `unit` (a sharded bank; units are written independently, by
    any number of processes)."""
    if unit is None:
        (folder / "scenarios").mkdir(exist_ok=True)
        stored = []
        for scenario, split, source_file in items:
            blob = scenario_bytes(scenario)
            entry = _entry(scenario, split, source_file, blob)
            (folder / entry.file).write_bytes(blob)
            stored.append(Stored(entry))
        return stored
    path = folder / shard_name(unit)
    path.parent.mkdir(parents=True, exist_ok=True)
    stored = []
    with tarfile.open(path, "w", format=tarfile.PAX_FORMAT) as tar:
        for scenario, split, source_file in items:
            blob = scenario_bytes(scenario)
            entry = _entry(scenario, split, source_file, blob)
            info = tarfile.TarInfo(entry.file)  # mtime 0, uid 0, mode 0644: the same bytes for the same scenes
            info.size, info.mode = len(blob), 0o644
            tar.addfile(info, io.BytesIO(blob))  # the member's data ends the archive, padded to 512-byte blocks
            stored.append(Stored(entry, unit, tar.offset - -(-len(blob) // tarfile.BLOCKSIZE) * tarfile.BLOCKSIZE,
                                 len(blob)))  # fmt: skip
    return stored


def _check_unique(stored: Iterable[Stored]) -> None:
    ids: set[str] = set()
    files: set[str] = set()
    for s in stored:
        if s.entry.id in ids:
            raise ScenarioError(f"{s.entry.id}: duplicate scenario id in one bank")
        if s.entry.file in files:
            raise ScenarioError(f"{s.entry.id}: file name {s.entry.file} collides with another id")
        ids.add(s.entry.id)
        files.add(s.entry.file)


def _column(field_name: str) -> str:
    """The index column of a `BankEntry` field: `file` is the shard's member name ("file" is `np.savez`'s own)."""
    return "member" if field_name == "file" else field_name


def _write_index(folder: Path, stored: list[Stored]) -> list[dict[str, object]]:
    """`index.npz` (the per-scenario columns); returns the manifest's list of shards."""
    columns = {_column(f.name): np.array([getattr(s.entry, f.name) for s in stored])
               for f in dataclasses.fields(BankEntry)}  # fmt: skip
    for name in ("shard", "offset", "size"):
        columns[name] = np.array([getattr(s, name) for s in stored], np.int64)
    buffer = io.BytesIO()
    np.savez(buffer, allow_pickle=False, **columns)
    (folder / INDEX).write_bytes(buffer.getvalue())
    counts = Counter(s.shard for s in stored)
    return [{"file": shard_name(unit), "n": counts[unit], "bytes": (folder / shard_name(unit)).stat().st_size,
             "sha256": file_sha256(folder / shard_name(unit))} for unit in sorted(counts)]  # fmt: skip


def finish_bank(folder: Path, stored: list[Stored], source: str, report: BankReport | None = None,
                extra: dict[str, object] | None = None) -> None:  # fmt: skip
    """The manifest (and for a sharded bank the index) of the scenarios `write_unit` wrote into `folder`, in the
    order of `stored`. A sharded bank's shards may hold members `stored` leaves out (an importer's duplicates)."""
    _check_unique(stored)
    report = report or BankReport()
    sharded = bool(stored) and stored[0].shard >= 0
    entries = [s.entry for s in stored]
    rows: dict[str, object] = {"shards": _write_index(folder, stored), "index": INDEX} if sharded else {
        "scenarios": [e.__dict__ for e in entries]}  # fmt: skip
    manifest = {
        "format": SHARDED_FORMAT if sharded else BANK_FORMAT,
        "catbench_version": __version__,
        "source": source,
        "sha256": bank_sha256(entries),
        "n_scenarios": len(entries),
        **rows,
        "skipped": report.skipped,
        "duplicates": report.duplicates,
        "repairs": report.repairs,
        "derived": report.derived,
        **(extra or {}),
    }
    (folder / MANIFEST).write_text(json.dumps(manifest, indent=1, sort_keys=True) + "\n")


def _chunks(items: Iterable, size: int) -> Iterator[list]:
    chunk: list = []
    for item in items:
        chunk.append(item)
        if len(chunk) == size:
            yield chunk
            chunk = []
    if chunk:
        yield chunk


def write_bank(
    items: Iterable[tuple[Scenario, str, str]],
    out: str | Path,
    source: str,
    report: BankReport | None = None,
    extra: dict[str, object] | None = None,
    shard_size: int | None = None,
) -> Path:
    """Write `(scenario, split, source_file)` items as a bank at `out`, atomically: a folder bank, or with
    `shard_size` a sharded bank of that many scenes per shard.

    Scenarios are written into a temporary sibling folder that is renamed onto `out` only when everything
    is in place, so an interrupted write leaves the previous bank (or nothing), never half a bank. An existing
    bank at `out` is replaced. Scenario ids must be unique; splits must be in `SPLITS`.
    """
    out = Path(out).resolve()
    with atomic_dir(out) as tmp:
        if shard_size is None:
            stored = write_unit(items, tmp, None)
        else:
            stored = [s for unit, chunk in enumerate(_chunks(items, shard_size)) for s in write_unit(chunk, tmp, unit)]
        finish_bank(tmp, stored, source, report, extra)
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
        if not isinstance(self.manifest, dict) or self.manifest.get("format") not in FORMATS.values():
            raise ScenarioError(f"{manifest_path}: field 'format' must be one of {sorted(FORMATS.values())}")
        self.sharded = self.manifest["format"] == SHARDED_FORMAT
        self._where: dict[str, tuple[str, int, int]] = {}
        if self.sharded:
            self.entries = self._read_index()
        else:
            try:
                self.entries = [BankEntry(**row) for row in self.manifest["scenarios"]]
            except (KeyError, TypeError) as err:
                raise ScenarioError(f"{manifest_path}: bad field 'scenarios' ({err})") from None
        self._by_id = {e.id: e for e in self.entries}

    def _read_index(self) -> list[BankEntry]:
        """A sharded bank's rows from `index.npz`, and where each scenario's bytes are."""
        path = self.path / str(self.manifest.get("index", INDEX))
        names = [f.name for f in dataclasses.fields(BankEntry)]
        try:
            with np.load(path, allow_pickle=False) as data:
                columns = {k: data[_column(k)].tolist() for k in (*names, "shard", "offset", "size")}
            shards = [str(s["file"]) for s in self.manifest["shards"]]
        except (OSError, ValueError, zipfile.BadZipFile, EOFError) as err:
            raise ScenarioError(f"{path}: unreadable bank index ({err})") from None
        except (KeyError, TypeError) as err:
            raise ScenarioError(f"{path}: bad bank index, missing {err}") from None
        by_unit = {int(Path(f).stem): f for f in shards}
        entries = [BankEntry(*row) for row in zip(*(columns[k] for k in names), strict=True)]
        for entry, unit, offset, size in zip(entries, columns["shard"], columns["offset"], columns["size"],
                                             strict=True):  # fmt: skip
            if unit not in by_unit:
                raise ScenarioError(f"{path}: {entry.id} is in shard {unit}, which the manifest does not list")
            self._where[entry.id] = (by_unit[unit], offset, size)
        return entries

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
        blob, origin = self._read(entry)
        if hashlib.sha256(blob).hexdigest() != entry.sha256:
            raise ScenarioError(f"{origin}: sha256 differs from the manifest (file changed or corrupt)")
        return scenario_from_bytes(blob, origin)

    def _read(self, entry: BankEntry) -> tuple[bytes, str]:
        """A scenario's bytes and where they are (`path`, or `shard:member` in a sharded bank)."""
        if not self.sharded:
            path = self.path / entry.file
            try:
                return path.read_bytes(), str(path)
            except FileNotFoundError:
                raise ScenarioError(f"{path}: scenario file listed in the manifest is missing") from None
        shard, offset, size = self._where[entry.id]
        path = self.path / shard
        try:
            with open(path, "rb") as f:
                f.seek(offset)
                return f.read(size), f"{path}:{entry.file}"
        except FileNotFoundError:
            raise ScenarioError(f"{path}: shard listed in the manifest is missing") from None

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
            "format": self.manifest["format"],
            **({"n_shards": len(self.manifest["shards"])} if self.sharded else {}),
        }

"""Reading scene sources (folder, ScenarioNet dataset, .pkl, tar / zip archive) as `(name, bytes)` in one pass."""

from __future__ import annotations

import lzma
import posixpath
import re
import tarfile
import zipfile
import zlib
from collections.abc import Iterator, Mapping
from pathlib import Path

from catbench.scenario.types import ScenarioError
from catbench.scenario.unpickle import safe_loads

SUMMARY_FILE = "dataset_summary.pkl"
MAPPING_FILE = "dataset_mapping.pkl"


def natural_key(name: str) -> tuple[tuple[int, int | str], ...]:
    """Sort key that orders "2.pkl" before "10.pkl" (digit runs compare as numbers)."""
    return tuple((0, int(part)) if part.isdigit() else (1, part) for part in re.split(r"(\d+)", name) if part)


def _is_scene_name(name: str) -> bool:
    base = posixpath.basename(name)
    return base.endswith(".pkl") and not base.startswith(".") and base not in (SUMMARY_FILE, MAPPING_FILE)


class SceneSource:
    """The scene pickles of a source, iterated once as `(source_file, bytes | ScenarioError)`.

    `source_file` is the path inside the source (e.g. "raw_scenes_500/12.pkl"). An entry that cannot be read
    comes as a `ScenarioError` in place of its bytes. Where the source is a ScenarioNet dataset, `listed` holds
    the source files its `dataset_summary.pkl` names (known once iteration has finished: an archive is read as
    one stream, so its summary may come after the scenes); only those belong to the source. `problems` collects
    source-level faults (a truncated archive) as `{"file", "reason"}`.
    """

    def __init__(self, src: str | Path):
        self.path = Path(src).expanduser()
        if not self.path.exists():
            raise ScenarioError(f"{self.path}: no such scene source")
        self.listed: set[str] | None = None
        self.problems: list[dict[str, str]] = []
        self.total: int | None = None
        if self.path.is_dir():
            self.kind = "folder"
        elif zipfile.is_zipfile(self.path):
            self.kind = "zip"
        elif self.path.suffix == ".pkl":
            self.kind = "pickle"
        elif tarfile.is_tarfile(self.path) or self._compressed_tar():
            self.kind = "tar"
        else:
            raise ScenarioError(f"{self.path}: not a folder, .pkl, .zip or .tar[.xz|.gz|.bz2] archive")
        self._names: list[str] | None = None
        if self.kind == "folder":
            self._names = self._folder_names()
            self.total = len(self._names)
        elif self.kind == "zip":
            self._names = self._zip_names()
            self.total = len(self._names)

    def _compressed_tar(self) -> bool:
        # tarfile.is_tarfile rejects an empty but well-formed compressed tar; recognise it by its name instead.
        return any(self.path.name.endswith(ext) for ext in (".tar", ".tar.xz", ".txz", ".tar.gz", ".tgz", ".tar.bz2"))

    def _summary_listing(self, summaries: Mapping[str, bytes], mappings: Mapping[str, bytes]) -> set[str] | None:
        """Source files named by the shallowest `dataset_summary.pkl`(s), resolved through the mapping."""
        if not summaries:
            return None
        depth = min(name.count("/") for name in summaries)
        listed: set[str] = set()
        for name, blob in summaries.items():
            if name.count("/") != depth:
                continue
            folder = posixpath.dirname(name)
            summary = safe_loads(blob, f"{self.path}:{name}")
            mapping_name = posixpath.join(folder, MAPPING_FILE)
            mapping = (
                safe_loads(mappings[mapping_name], f"{self.path}:{mapping_name}") if mapping_name in mappings else {}
            )
            if not isinstance(summary, Mapping) or not isinstance(mapping, Mapping):
                raise ScenarioError(f"{self.path}:{name}: dataset summary and mapping must be dicts")
            for file in summary:
                sub = str(mapping.get(file, ""))
                listed.add(posixpath.normpath(posixpath.join(folder, sub, str(file))))
        return listed

    def _folder_names(self) -> list[str]:
        names = [p.relative_to(self.path).as_posix() for p in self.path.rglob("*.pkl") if p.is_file()]
        summaries = {n: (self.path / n).read_bytes() for n in names if posixpath.basename(n) == SUMMARY_FILE}
        mappings = {n: (self.path / n).read_bytes() for n in names if posixpath.basename(n) == MAPPING_FILE}
        self.listed = self._summary_listing(summaries, mappings)
        if self.listed is not None:
            return sorted(self.listed, key=natural_key)
        return sorted((n for n in names if _is_scene_name(n)), key=natural_key)

    def _zip_names(self) -> list[str]:
        with zipfile.ZipFile(self.path) as archive:
            names = [i.filename for i in archive.infolist() if not i.is_dir() and i.filename.endswith(".pkl")]
            summaries = {n: archive.read(n) for n in names if posixpath.basename(n) == SUMMARY_FILE}
            mappings = {n: archive.read(n) for n in names if posixpath.basename(n) == MAPPING_FILE}
        self.listed = self._summary_listing(summaries, mappings)
        if self.listed is not None:
            return sorted(self.listed, key=natural_key)
        return sorted((n for n in names if _is_scene_name(n)), key=natural_key)

    def __iter__(self) -> Iterator[tuple[str, bytes | ScenarioError]]:
        if self.kind == "pickle":
            yield self.path.name, self.path.read_bytes()
        elif self.kind == "folder":
            for name in self._names or []:
                try:
                    yield name, (self.path / name).read_bytes()
                except OSError as err:
                    yield name, ScenarioError(f"{name}: cannot read ({err.strerror or err})")
        elif self.kind == "zip":
            with zipfile.ZipFile(self.path) as archive:
                members = set(archive.namelist())
                for name in self._names or []:
                    if name not in members:
                        yield name, ScenarioError(f"{name}: listed in {SUMMARY_FILE} but not in the archive")
                        continue
                    try:
                        yield name, archive.read(name)
                    except (zipfile.BadZipFile, zlib.error, OSError, EOFError) as err:
                        yield name, ScenarioError(f"{name}: unreadable zip member ({err})")
        else:
            yield from self._iter_tar()

    def _iter_tar(self) -> Iterator[tuple[str, bytes | ScenarioError]]:
        summaries: dict[str, bytes] = {}
        mappings: dict[str, bytes] = {}
        last = "(start)"
        try:
            with tarfile.open(self.path, mode="r|*") as archive:
                for member in archive:
                    name = posixpath.normpath(member.name)
                    if not member.isfile() or not name.endswith(".pkl"):
                        continue
                    handle = archive.extractfile(member)
                    blob = handle.read() if handle is not None else b""
                    last = name
                    base = posixpath.basename(name)
                    if base == SUMMARY_FILE:
                        summaries[name] = blob
                    elif base == MAPPING_FILE:
                        mappings[name] = blob
                    elif _is_scene_name(name):
                        yield name, blob
        except (tarfile.TarError, EOFError, lzma.LZMAError, zlib.error, OSError) as err:
            reason = f"archive unreadable after member {last} ({type(err).__name__}: {err}); later members lost"
            self.problems.append({"file": self.path.name, "reason": reason})
        self.listed = self._summary_listing(summaries, mappings)


def iter_source_records(src: str | Path) -> Iterator[tuple[str, bytes | ScenarioError]]:
    """`(source_file, bytes | ScenarioError)` for every scene pickle of `src`; see `SceneSource`."""
    return iter(SceneSource(src))

"""The bank: a source's files converted, split by `split_rule`, skips and duplicates listed, written atomically."""

from __future__ import annotations

import dataclasses
import itertools
import posixpath
import re
from collections.abc import Iterable
from pathlib import Path

from tqdm import tqdm

from catbench.constants import DEFAULT_TEST_FRACTION, N_FRAMES
from catbench.io import atomic_dir
from catbench.scenario.bank import BankReport, finish_bank, hash_split, write_bank, write_unit
from catbench.scenario.executor import Executor
from catbench.scenario.importer.convert import Converted, convert_record
from catbench.scenario.importer.fields import RecordError
from catbench.scenario.importer.sources import SUMMARY_FILE, SceneSource, natural_key
from catbench.scenario.types import ScenarioError
from catbench.scenario.unpickle import safe_loads

SPLIT_RULES = ("auto", "cat500", "hash")
"""How `import_scenes` splits scenes into train and test:

- "cat500": the CAT paper's 500 WOMD files `<i>.pkl`: train = the scenes of files 0..399, test = those of files
  400..499 that are not in train, once each (the data README's leak-free split: 399 / 98).
- "hash": test when sha256 of the source scene id, read as a fraction of 2**64, is below `test_fraction`, so all
  windows of a scene share a split and the split does not depend on which other files are imported.
- "auto": "cat500" when the source files are exactly `0.pkl` .. `499.pkl` (optionally in one folder), else "hash".
  A source named as the CAT release (`CAT500_NAME`) that lacks some of those files is not split by "hash" silently:
  `import_scenes` refuses it unless `allow_partial`, and then says which rule it used.
"""

CAT500_FILES = 500
CAT500_TRAIN_FILES = 400
CAT500_NAME = "raw_scenes_500"
"""The CAT release's folder (and archive) name; a source so named is meant to be the whole 500-file set."""
_CAT500_NAME = re.compile(r"^(?:[^/]+/)?(\d+)\.pkl$")


def resolve_split_rule(split_rule: str, source_files: Iterable[str]) -> str:
    """The concrete rule ("cat500" or "hash") for `split_rule` given every source file name (good or bad)."""
    if split_rule not in SPLIT_RULES:
        raise ScenarioError(f"split_rule {split_rule!r} is not one of {SPLIT_RULES}")
    files = list(source_files)
    matches = [_CAT500_NAME.match(f) for f in files]
    if split_rule == "cat500":
        bad = [f for f, m in zip(files, matches, strict=True) if m is None]
        if bad:
            raise ScenarioError(f"split rule cat500 needs files named <index>.pkl; got {bad[0]!r}")
        return "cat500"
    if split_rule == "hash":
        return "hash"
    indices = sorted(int(m.group(1)) for m in matches if m is not None)
    folders = {posixpath.dirname(f) for f in files}
    return "cat500" if indices == list(range(CAT500_FILES)) and len(folders) == 1 else "hash"


def _partial_notes(source: SceneSource, files: list[str], split_rule: str, rule: str) -> list[str]:
    """Why the import holds less than the source meant to: an archive that ends early, or a CAT-500-named source
    that lacks some of its 500 files (which "auto" would otherwise split by hash without a word)."""
    notes = [f"{source.path}: {p['reason']}" for p in source.problems]
    matches = [_CAT500_NAME.match(f) for f in files]
    named = source.path.name.startswith(CAT500_NAME) or all(f.startswith(f"{CAT500_NAME}/") for f in files)
    indices = {int(m.group(1)) for m in matches if m is not None}
    cat500_named = named and None not in matches and len({posixpath.dirname(f) for f in files}) == 1
    if split_rule == "auto" and rule == "hash" and cat500_named and indices < set(range(CAT500_FILES)):
        notes.append(
            f"{source.path}: {len(indices)} of the {CAT500_FILES} CAT files ({CAT500_NAME}/0.pkl .. {CAT500_FILES - 1}"
            f".pkl) are there: split rule hash used, not cat500 (the paper's 399/98 split)"
        )
    return notes


def _cat500_split(source_file: str) -> str:
    match = _CAT500_NAME.match(source_file)
    assert match is not None  # resolve_split_rule checked every name
    return "train" if int(match.group(1)) < CAT500_TRAIN_FILES else "test"


def _convert_one(source_file: str, data: bytes | ScenarioError, window_stride: int | None) -> Converted | str:
    """One source file converted, or the reason it was not."""
    try:
        if isinstance(data, ScenarioError):
            raise data
        return convert_record(safe_loads(data, source_file), source_file, window_stride)
    except RecordError as err:
        return err.reason
    except ScenarioError as err:
        return str(err).removeprefix(f"{source_file}: ")


def _only_listed(source: SceneSource, results: dict, failures: dict[str, str]) -> tuple[dict, dict[str, str]]:
    """Only the files a dataset summary lists, when the source has one (a listed file it lacks is a failure)."""
    if source.listed is None:
        return results, failures
    results = {f: r for f, r in results.items() if f in source.listed}
    failures = {f: r for f, r in failures.items() if f in source.listed}
    seen = set(results) | set(failures)
    for missing in source.listed - seen:
        failures[missing] = f"listed in {SUMMARY_FILE} but not found in the source"
    return results, failures


def _convert_files(
    source: SceneSource, window_stride: int | None, progress: bool
) -> tuple[dict[str, Converted], dict[str, str]]:
    """Every file of `source` converted, or the reason it was not (a file a dataset summary lists but the source
    lacks included); only the files the summary lists, when it has one."""
    results: dict[str, Converted] = {}
    failures: dict[str, str] = {}
    bar = tqdm(source, total=source.total, unit="file", desc="import", disable=not progress, leave=False)
    for source_file, data in bar:
        converted = _convert_one(source_file, data, window_stride)
        if isinstance(converted, str):
            failures[source_file] = converted
        else:
            results[source_file] = converted
    bar.close()
    return _only_listed(source, results, failures)


def _shard_unit(_state: None, unit: tuple[str, int, list[tuple[str, bytes | ScenarioError]], int | None]) -> list:
    """A batch of source files converted in a worker, their scenarios written as shard `index` of the bank being
    built in `folder` (split "train" for now: the split needs every file's scene id); per file (file, the
    conversion less its scenarios or the failure, where its scenarios were stored)."""
    folder, index, batch, window_stride = unit
    converted = [(f, _convert_one(f, data, window_stride)) for f, data in batch]
    items = [(sc, "train", f) for f, conv in converted if not isinstance(conv, str) for sc in conv.scenarios]
    stored = iter(write_unit(items, Path(folder), index))
    out = []
    for f, conv in converted:
        if isinstance(conv, str):
            out.append((f, conv, []))
        else:
            out.append((f, conv._replace(scenarios=[]), [next(stored) for _ in conv.scenarios]))
    return out


def _convert_sharded(
    source: SceneSource, folder: Path, window_stride: int | None, shard_size: int, executor: Executor, progress: bool
) -> tuple[dict[str, Converted], dict[str, str], dict]:
    """`_convert_files` on `executor`, `shard_size` source files per unit, each unit writing its shard into
    `folder`; the results hold no scenarios (they are on disk), the third dict says where each file's are."""
    from catbench.scenario.executor import raise_failures, run_units

    def units():
        batch: list = []
        for item in tqdm(source, total=source.total, unit="file", desc="import", disable=not progress, leave=False):
            batch.append(item)
            if len(batch) == shard_size:
                yield (str(folder), next(counter), batch, window_stride)
                batch = []
        if batch:
            yield (str(folder), next(counter), batch, window_stride)

    counter = itertools.count()
    results, failures, stored, failed = {}, {}, {}, []
    for outcome in run_units(executor, _shard_unit, units()):
        if outcome.error is not None:
            failed.append((f"shard {outcome.unit[1]}", outcome.error))
            continue
        for file, conv, where in outcome.value:
            if isinstance(conv, str):
                failures[file] = conv
            else:
                results[file], stored[file] = conv, where
    raise_failures(failed, next(counter), "import unit")
    results, failures = _only_listed(source, results, failures)
    return results, failures, stored


def import_scenes(
    src: str | Path,
    out: str | Path,
    test_fraction: float = DEFAULT_TEST_FRACTION,
    window_stride: int | None = None,
    progress: bool = True,
    split_rule: str = "auto",
    allow_partial: bool = False,
    shard_size: int | None = None,
    executor: Executor | None = None,
) -> Path:
    """Import every scene of `src` (see `SceneSource`) into a bank at `out`, written atomically; returns `out`.

    Bad files are skipped and listed with the reason in the manifest's `skipped`; duplicate scene ids are kept once
    (first file in natural order) and listed in `duplicates`; box repairs of the kept scenarios are listed, with
    their source file, in `repairs`, and what was derived for their maps in `derived` (see `Converted`). Raises
    `ScenarioError` when `src` holds no scene pickle (e.g. an empty archive) or none of them yields a scenario,
    and, unless `allow_partial`, when the source holds less than it should (an archive that ends early, an
    incomplete CAT 500 set); with `allow_partial` those notes go into the manifest's `partial`.

    With `shard_size`: a sharded bank, `shard_size` source files converted per unit on `executor` (default: this
    process), each unit writing one shard; the scenarios and the bank sha256 are those of the folder bank. A shard
    may then hold a duplicate's scenarios that the index leaves out (which file is kept needs every file).
    """
    if not 0.0 <= test_fraction <= 1.0:
        raise ScenarioError(f"test_fraction must be in [0, 1], got {test_fraction}")
    if window_stride is not None and window_stride < 1:
        raise ScenarioError(f"window_stride must be >= 1, got {window_stride}")
    source = SceneSource(src)
    if shard_size is None:
        results, failures = _convert_files(source, window_stride, progress)
        counts = {f: len(r.scenarios) for f, r in results.items()}
        kept, source_name, report, extra = _plan(source, results, counts, failures, split_rule, test_fraction,
                                                 allow_partial, window_stride)  # fmt: skip
        items = [(scenario, split, file) for file, split in kept for scenario in results[file].scenarios]
        written = tqdm(items, unit="scenario", desc="write", disable=not progress, leave=False)
        return write_bank(written, out, source=source_name, report=report, extra=extra)
    out = Path(out).resolve()
    with atomic_dir(out) as tmp:
        results, failures, where = _convert_sharded(source, tmp, window_stride, shard_size, executor or Executor(),
                                                    progress)  # fmt: skip
        counts = {f: len(w) for f, w in where.items()}
        kept, source_name, report, extra = _plan(source, results, counts, failures, split_rule, test_fraction,
                                                 allow_partial, window_stride)  # fmt: skip
        stored = [dataclasses.replace(s, entry=dataclasses.replace(s.entry, split=split))
                  for file, split in kept for s in where[file]]  # fmt: skip
        finish_bank(tmp, stored, source_name, report, extra)
    return out


def _plan(source: SceneSource, results: dict[str, Converted], counts: dict[str, int], failures: dict[str, str],
          split_rule: str, test_fraction: float, allow_partial: bool, window_stride: int | None,
          ) -> tuple[list[tuple[str, str]], str, BankReport, dict[str, object]]:  # fmt: skip
    """Which files' scenarios the bank keeps (of `counts[file]` scenarios each), with their split, in order; the
    bank's source, report and extra manifest fields (`import_scenes`)."""
    files = sorted(set(results) | set(failures), key=natural_key)
    if not files:
        problems = "".join(f"; {p['reason']}" for p in source.problems)
        raise ScenarioError(f"{source.path}: no scene pickles (*.pkl) found (empty archive or folder?){problems}")
    rule = resolve_split_rule(split_rule, files)
    partial = _partial_notes(source, files, split_rule, rule)
    if partial and not allow_partial:
        raise ScenarioError("; ".join(partial) + f"; --allow-partial uses the {len(files)} scene files read")

    skipped = list(source.problems)
    by_scene: dict[str, list[str]] = {}
    for file in files:
        if file in failures:
            skipped.append({"file": file, "reason": failures[file]})
            continue
        conv = results[file]
        skipped.extend({"file": file, "reason": reason} for reason in conv.skipped)
        if counts[file]:
            by_scene.setdefault(conv.scene_id, []).append(file)
    duplicates: list[dict[str, object]] = [
        {"scene_id": scene, "files": kept_files, "kept": kept_files[0]}
        for scene, kept_files in by_scene.items()
        if len(kept_files) > 1
    ]
    kept, repairs, derived = [], [], []
    for scene, scene_files in by_scene.items():
        file = scene_files[0]
        kept.append((file, _cat500_split(file) if rule == "cat500" else hash_split(scene, test_fraction)))
        repairs.extend({**r, "file": file} for r in results[file].repairs)
        derived.extend({**d, "file": file} for d in results[file].derived)
    if not kept:
        first = "; ".join(f"{s['file']}: {s['reason']}" for s in skipped[:3])
        raise ScenarioError(f"{source.path}: no scenario could be imported ({len(skipped)} skipped; {first})")
    datasets = "+".join(sorted({results[f[0]].dataset for f in by_scene.values()}))
    extra = {
        "split_rule": rule,
        "test_fraction": test_fraction if rule == "hash" else None,
        "window_stride": window_stride or N_FRAMES,
        "n_source_files": len(files),
        **({"partial": partial} if partial else {}),
    }
    return kept, f"{datasets}:{source.path.resolve()}", BankReport(skipped, duplicates, repairs, derived), extra

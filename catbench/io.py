"""Writing results safely and naming the code that wrote them: the one atomic write and the one git reader.

Every stage writes its files through `write_atomic` (bytes or text) or `atomic_path` (for writers that want a file
name: video encoders, SB3's `save`), and whole folders (a scenario bank) through `atomic_dir`, so that an
interrupted run leaves the previous file or none, never half a file. The result gets the usual permissions (0666
for a file, 0777 for a folder, less the process umask, as `open` and `mkdir` would give them), not the 0600 / 0700
of the temporary it was written to: a results folder stays readable by whoever may read the folder.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import tempfile
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from functools import cache
from pathlib import Path
from typing import Any


def _umask() -> int:
    """The process umask (read by setting and restoring it: POSIX has no read-only call)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def atomic_path(path: str | Path) -> Iterator[Path]:
    """A temporary sibling of `path` to write to; renamed onto `path` when the block ends without an exception,
    removed otherwise. The suffix is kept, so writers that pick a format by suffix still do."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(prefix=f".{path.name}.", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


@contextmanager
def atomic_dir(path: str | Path) -> Iterator[Path]:
    """A temporary sibling folder to fill; it replaces `path` (a folder, if any) when the block ends without an
    exception and is removed otherwise, so readers see the old folder or the new one, never half of one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.tmp-", dir=path.parent))
    try:
        yield tmp
        os.chmod(tmp, 0o777 & ~_umask())
        if path.exists():
            old = path.with_name(f".{path.name}.old-{os.getpid()}")
            path.rename(old)
            tmp.rename(path)
            shutil.rmtree(old)
        else:
            tmp.rename(path)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def write_atomic(path: str | Path, data: bytes | str) -> Path:
    """Write `data` (text is UTF-8 encoded) to `path` atomically, creating its folder; returns the path."""
    blob = data.encode() if isinstance(data, str) else data
    with atomic_path(path) as tmp:
        tmp.write_bytes(blob)
    return Path(path)


def write_csv(path: str | Path, columns: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> Path:
    """A results table: `rows` (dicts of `columns`; floats to 6 significant digits) written as they come to a
    temporary sibling, renamed onto `path` when whole; returns the path."""
    import csv

    with atomic_path(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns), lineterminator="\n")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in row.items()})
    return Path(path)


@cache
def _git(*args: str) -> str | None:
    try:
        out = subprocess.run(
            ["git", "-C", str(Path(__file__).resolve().parent), *args],
            capture_output=True, text=True, timeout=5, check=True,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip()


def file_sha256(path: str | Path) -> str:
    """The sha256 of a file's bytes: what names a policy, weight or entry file in records."""
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def git_sha(mark_dirty: bool = False) -> str | None:
    """The commit of the catbench checkout, or None outside a git checkout (an installed wheel); with `mark_dirty`,
    "+dirty" is appended when the checkout has uncommitted changes. Read once per process, so a run that lasts
    while the checkout changes still names the code it started with."""
    sha = _git("rev-parse", "HEAD") or None
    if sha is None or not mark_dirty:
        return sha
    return sha + ("+dirty" if _git("status", "--porcelain") else "")

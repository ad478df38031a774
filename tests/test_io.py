"""The one atomic write: results land whole, with the permissions the umask gives, or not at all."""

from __future__ import annotations

import os
import re
import stat

import pytest

from catbench.io import atomic_dir, atomic_path, git_sha, write_atomic


@pytest.fixture(params=[0o022, 0o077])
def umask(request):
    old = os.umask(request.param)
    yield request.param
    os.umask(old)


def mode(path) -> int:
    return stat.S_IMODE(os.stat(path).st_mode)


def test_write_atomic_gives_the_umask_permissions_not_the_temporary_files(tmp_path, umask):
    path = write_atomic(tmp_path / "deep" / "summary.json", "{}\n")
    assert path.read_text() == "{}\n"
    assert mode(path) == 0o666 & ~umask  # 0644 under the usual umask 022, not mkstemp's 0600
    assert os.listdir(path.parent) == ["summary.json"]


def test_an_interrupted_write_keeps_the_previous_file_and_leaves_no_temporary(tmp_path):
    path = write_atomic(tmp_path / "table.md", b"old")
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        assert tmp.suffix == ".md" and tmp.parent == tmp_path
        tmp.write_bytes(b"half")
        raise RuntimeError("interrupted")
    assert path.read_bytes() == b"old" and os.listdir(tmp_path) == ["table.md"]


def test_atomic_dir_replaces_a_folder_whole(tmp_path, umask):
    out = tmp_path / "bank"
    with atomic_dir(out) as tmp:
        (tmp / "a").write_text("1")
    with pytest.raises(RuntimeError), atomic_dir(out) as tmp:
        (tmp / "b").write_text("2")
        raise RuntimeError("interrupted")
    assert os.listdir(out) == ["a"] and os.listdir(tmp_path) == ["bank"]
    with atomic_dir(out) as tmp:
        (tmp / "c").write_text("3")
    assert os.listdir(out) == ["c"] and os.listdir(tmp_path) == ["bank"]
    assert mode(out) == 0o777 & ~umask


def test_rollout_rows_csv_is_written_with_the_umask_permissions(tmp_path, umask):
    from catbench.bench.rollout import write_rows_csv

    path = write_rows_csv([], tmp_path / "episodes.csv")
    assert mode(path) == 0o666 & ~umask and path.read_text().startswith("scenario_id")


def test_git_sha_names_a_commit_or_nothing():
    sha = git_sha()
    assert sha is None or re.fullmatch(r"[0-9a-f]{40}", sha)
    dirty = git_sha(mark_dirty=True)
    assert dirty is None or re.fullmatch(r"[0-9a-f]{40}(\+dirty)?", dirty)

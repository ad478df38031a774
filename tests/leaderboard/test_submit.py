"""`leaderboard submit` from a run folder: a partial run is refused in one line, and `--method` picks one method of
a folder that holds several."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from catbench.bench.generation import GenerationConfig, run_generation
from catbench.cli import main


@pytest.fixture(scope="module")
def runs(synthetic_bank, tmp_path_factory) -> dict[str, Path]:
    """raw and rule against replay: on the whole test split, and on its first 2 scenes (`--limit 2`)."""
    out = {}
    for name, limit in (("whole", None), ("partial", 2)):
        out[name] = tmp_path_factory.mktemp("submit") / name
        config = GenerationConfig(agents=("replay",), methods=("raw", "rule"), seed=0, limit=limit, workers=1)
        run_generation(synthetic_bank, out[name], config, progress=False)
    return out


def _submit(results: Path, bank, out: Path, *extra: str) -> int:
    return main(["leaderboard", "submit", "--results", str(results), "--out", str(out), "--bank", str(bank.path),
                 *extra])  # fmt: skip


def test_a_partial_run_is_refused_in_one_line(runs, synthetic_bank, tmp_path, capsys):
    out = tmp_path / "entries"
    assert _submit(runs["partial"], synthetic_bank, out, "--name", "part", "--method", "rule") == 2
    n = len(synthetic_bank.ids("test"))
    assert capsys.readouterr().err == (f"error: {out / 'part.json'}: not written: $.episodes: covers 2 of {n} test "
                                       "scenes; the board takes whole splits\n")  # fmt: skip
    assert not out.exists() or not any(out.iterdir())


def test_method_picks_one_method_of_several(runs, synthetic_bank, tmp_path, capsys):
    out = tmp_path / "entries"
    assert _submit(runs["whole"], synthetic_bank, out, "--name", "mine") == 2  # two methods, one name
    assert "put {method} in it, or pick one with --method" in capsys.readouterr().err
    assert _submit(runs["whole"], synthetic_bank, out, "--name", "mine", "--method", "rule") == 0
    assert capsys.readouterr().out == f"wrote {out / 'mine.json'}\n"
    assert [p.name for p in out.iterdir()] == ["mine.json"]
    entry = json.loads((out / "mine.json").read_text())
    assert entry["method"]["parameters"]["method"] == "rule" and entry["method"]["description"] == "Rule-based"
    assert _submit(runs["whole"], synthetic_bank, out, "--name", "other", "--method", "cat5") == 2
    assert capsys.readouterr().err.strip().endswith("holds no method 'cat5' (it holds raw, rule)")


def test_a_description_that_is_not_plain_text_is_one_line(runs, synthetic_bank, tmp_path, capsys):
    argv = ["--name", "mine", "--method", "raw", "--description", "best *ever*, see https://example.org"]
    assert _submit(runs["whole"], synthetic_bank, tmp_path / "entries", *argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("error: $.method.description: Value error, holds a link"), err

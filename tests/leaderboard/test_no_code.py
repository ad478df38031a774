"""Nothing in a submission is code: a generator, agent or any other part is a registered name, and `validate`,
`verify` and `cross` refuse anything else in one line naming the file and field, importing nothing the entry names
and running nothing (a module on the path that would mark its import, a shell command in the options)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from catbench.cli import main
from catbench.leaderboard.board import default_root

ROOT = default_root()
TRAP = "catbench_trap_module"
"""A module on the path whose import writes a file: the test fails if any command imports it."""


@pytest.fixture
def trap(tmp_path, monkeypatch) -> Path:
    """The marker file the trap module's import (or the options' shell command) would write."""
    marker = tmp_path / "ran"
    (tmp_path / f"{TRAP}.py").write_text(f"open({str(marker)!r}, 'w').close()\nclass Gen:\n    pass\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    yield marker
    assert not marker.exists() and TRAP not in sys.modules, "a submission's code ran"


def _entry(name: str) -> dict:
    data = json.loads(next((ROOT / "submissions").glob(f"*/{name}.json")).read_text())
    return {**data, "status": "self-reported", "verification": None}  # edited below, so no longer verified


def _write(data: dict, folder: Path) -> Path:
    path = folder / "submissions" / data["track"] / f"{data['method']['name']}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(data))
    return path


def _one_line(capsys) -> str:
    captured = capsys.readouterr()
    lines = (captured.out + captured.err).strip().splitlines()
    assert "Traceback" not in captured.err and len(lines) <= 2, lines  # the problem, then validate's count
    return lines[0]


CALLABLES = ("os:system", "builtins:eval", "subprocess:run", f"{TRAP}:Gen", TRAP, "catbench.adversary.cat:CATGenerator")


@pytest.mark.parametrize("generator", CALLABLES)
def test_a_generator_that_is_not_a_registered_name_is_refused_everywhere(generator, trap, tmp_path, capsys):
    data = _entry("synthetic-raw")
    data["method"]["parameters"].update(generator=generator, options={"command": f"touch {trap}"})
    path = _write(data, tmp_path)
    field = f"{path}: $.method.parameters.generator: {json.dumps(generator)} is not a registered generator"
    assert main(["leaderboard", "validate", str(path)]) == 1
    assert _one_line(capsys).startswith(field)
    assert main(["leaderboard", "verify", str(path)]) == 2
    assert _one_line(capsys).startswith(f"error: {path} is not valid (run `leaderboard validate`): "
                                        f"$.method.parameters.generator: {json.dumps(generator)}")  # fmt: skip
    _write(_entry("synthetic-idm"), tmp_path)
    assert main(["leaderboard", "cross", "--root", str(tmp_path), "--limit", "1"]) == 2
    assert _one_line(capsys).startswith(f"error: refusing an invalid submission: {field}")


HOSTILE = {
    "an agent path": ("synthetic-raw", lambda p: p.update(agents=["replay", "os:system"]),
                      '$.method.parameters.agents[1]: "os:system" is not a registered agent'),
    "an extra key": ("synthetic-raw", lambda p: p.update(factory=f"{TRAP}:Gen"),
                     "$.method.parameters.factory: unknown key; generator entries hold method, agents, generator, "
                     "options, rounds"),
    "options not an object": ("synthetic-raw", lambda p: p.update(options="os:system"),
                              "$.method.parameters.options: needs the generator's options as an object"),
    "a policy's agent path": ("synthetic-idm", lambda p: p.update(agent="builtins:eval"),
                              "$.method.parameters.agent: 'builtins:eval' is not a registered agent"),
    "a policy's pipeline": ("synthetic-idm", lambda p: p.update(pipeline=f"{TRAP}:make"),
                            "$.method.parameters.pipeline: unknown key; policy entries hold agent, policy_files"),
}  # fmt: skip


@pytest.mark.parametrize("case", sorted(HOSTILE))
def test_validate_refuses_code_anywhere_in_the_parameters(case, trap, tmp_path, capsys):
    name, edit, expected = HOSTILE[case]
    data = _entry(name)
    edit(data["method"]["parameters"])
    path = _write(data, tmp_path)
    assert main(["leaderboard", "validate", str(path)]) == 1
    assert _one_line(capsys).startswith(f"{path}: {expected}")

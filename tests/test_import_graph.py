"""The package's import structure: what a generator import loads, no import circles, stages import downwards."""

from __future__ import annotations

import ast
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path

HEAVY = ("mujoco", "gymnasium", "torch", "stable_baselines3", "catbench.env", "catbench.sim", "catbench.prior")


def test_importing_the_adversary_loads_no_simulator_env_or_torch():
    # `import catbench` itself registers the Gymnasium env (catbench/__init__.py), so what the adversary package
    # adds is measured after it.
    code = (
        "import sys, catbench; before = set(sys.modules); import catbench.adversary; "
        f"heavy = {HEAVY!r}; "
        "print(sorted(m for m in set(sys.modules) - before if m.split('.')[0] in heavy or m.startswith(heavy)))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_generators_load_torch_only_where_a_learned_model_is_used():
    code = (
        "import sys; import catbench.adversary.cat, catbench.adversary.m2i, catbench.adversary.rule; "
        "print('torch' in sys.modules, 'mujoco' in sys.modules)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["False", "False"]


PACKAGE = Path(__file__).resolve().parents[1] / "catbench"
STAGES = ("scenario", "sim", "env", "prior", "adversary", "agents", "train", "bench", ("leaderboard", "render"), "cli")
BASE = {"__init__", "constants", "episode", "errors", "geometry", "io", "kernels", "kinematics", "registry"}
"""Modules below `scenario` (`catbench.X`); `testing` builds scenarios (a `scenario` module), `__main__` runs `cli`."""
PLACED = {"testing": "scenario", "__main__": "cli"}


def _modules() -> dict[str, Path]:
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = ("catbench", *path.relative_to(PACKAGE).with_suffix("").parts)
        out[".".join(parts[:-1] if parts[-1] == "__init__" else parts)] = path
    return out


def _imports(name: str, path: Path, modules: Mapping[str, Path]) -> set[str]:
    """The catbench modules `name` imports anywhere in its file (function bodies included): `from P import x` is
    an edge to P.x when that is a module, else to P; the parent packages Python runs on the way are not edges."""
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    out = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join([*anchor, *([base] if base else [])])
            for alias in node.names:
                out.add(f"{base}.{alias.name}" if f"{base}.{alias.name}" in modules else base)
    return {m for m in out if m in modules and m != name}


def _graph() -> dict[str, set[str]]:
    modules = _modules()
    return {name: _imports(name, path, modules) for name, path in modules.items()}


def _cycles(graph: Mapping[str, set[str]]) -> list[list[str]]:
    """Strongly connected components of more than one module (Tarjan's algorithm)."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    out: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        for w in sorted(graph[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                out.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return out


def _top(module: str) -> str:
    """The stage package (or base module) a module belongs to."""
    top = module.split(".")[1] if "." in module else "__init__"
    return PLACED.get(top, top)


def _rank(module: str) -> int:
    top = _top(module)
    if top in BASE:
        return -1
    for rank, stage in enumerate(STAGES):
        if top == stage or top in stage:
            return rank
    raise AssertionError(f"{module}: not in a stage; add it to STAGES or BASE")


def test_no_import_circle_even_behind_function_level_imports():
    assert _cycles(_graph()) == []


def test_a_stage_imports_only_lower_stages():
    def upward(src: str, dst: str) -> bool:  # peers of one stage (leaderboard, render) do not import each other
        return _rank(dst) > _rank(src) or (_rank(dst) == _rank(src) >= 0 and _top(dst) != _top(src))

    found = {f"{s} -> {d}" for s, dsts in _graph().items() for d in dsts if upward(s, d)}
    assert sorted(found) == []


def test_the_cycle_finder_sees_a_circle():
    assert _cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]


def test_the_env_is_registered_whichever_of_catbench_and_gymnasium_comes_first():
    import subprocess
    import sys

    probe = (
        "import sys, {first}, {second}\n"
        "import gymnasium as gym\n"
        "assert 'catbench/CATDrive-v0' in gym.registry\n"
        "print(type(gym.make('catbench/CATDrive-v0').unwrapped).__name__)\n"
    )
    for first, second in (("catbench", "gymnasium"), ("gymnasium", "catbench")):
        done = subprocess.run([sys.executable, "-c", probe.format(first=first, second=second)],
                              capture_output=True, text=True, timeout=120)  # fmt: skip
        assert done.returncode == 0 and done.stdout.strip() == "CATDriveEnv", done.stderr


def test_the_env_id_with_the_module_prefix_needs_no_import_of_catbench():
    # docs/api.md: `gym.make("catbench:catbench/CATDrive-v0")` imports the package itself.
    import subprocess
    import sys

    probe = "import gymnasium as gym\nprint(type(gym.make('catbench:catbench/CATDrive-v0').unwrapped).__name__)\n"
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert done.returncode == 0 and done.stdout.strip() == "CATDriveEnv", done.stderr

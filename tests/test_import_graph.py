"""The package's import structure: what a generator import loads, no import circles, stages import downwards."""

from __future__ import annotations

import subprocess
import sys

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

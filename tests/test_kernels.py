"""Pinned kernels (`catbench.kernels`): which commands pin, that pinning refuses to come too late, and that a pinned
`eval` gives the same rows whatever kernel families the surrounding environment forces (docs/measured.md,
"Pinned kernels")."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

from catbench import kernels

XEON_LIKE = {"OPENBLAS_CORETYPE": "SkylakeX", "ATEN_CPU_CAPABILITY": "avx512", "NPY_DISABLE_CPU_FEATURES": "",
             "MKL_CBWR": "AUTO", "MKL_ENABLE_INSTRUCTIONS": "AVX512", "DNNL_MAX_CPU_ISA": "ALL"}  # fmt: skip
"""What an AVX-512 Intel machine picks by itself (or forces): the other kernel families this CPU can run."""
NATIVE_EPYC = {"OPENBLAS_CORETYPE": "Haswell"}
"""This workplace's AMD machines force OpenBLAS's Haswell kernels in their environment."""


@pytest.mark.parametrize(
    ("argv", "mode"),
    [(["train", "--steps", "5"], "native"), (["bench", "training", "--out", "x"], "native"),
     (["bench", "sim"], "native"), (["eval", "--agent", "idm"], "pinned"), (["bench", "generation"], "pinned"),
     (["run"], "pinned"),
     (["leaderboard", "verify", "f.json"], "pinned"), (["render"], "pinned")],
)  # fmt: skip
def test_results_are_pinned_and_training_and_speed_benchmarks_are_not(argv, mode, monkeypatch):
    monkeypatch.delenv(kernels.MODE_VAR, raising=False)
    assert kernels.mode_for(argv) == mode
    monkeypatch.setenv(kernels.MODE_VAR, "native" if mode == "pinned" else "pinned")
    assert kernels.mode_for(argv) != mode  # CATBENCH_KERNELS forces either


def test_pinning_after_numpy_loaded_is_refused(monkeypatch):
    import numpy  # noqa: F401  (loaded: its kernels are chosen)

    for key in kernels.PINNED_ENV:
        monkeypatch.delenv(key, raising=False)
    with pytest.raises(RuntimeError, match="already loaded"):
        kernels.pin()
    assert kernels.active() == "native"


def _child_env(outer: dict[str, str]) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in kernels.PINNED_ENV and k != kernels.MODE_VAR}
    env.update(outer)
    return env


def test_the_pinned_libraries_are_what_a_pinned_command_runs():
    probe = ("import catbench.kernels as k; k.pin(); import numpy, torch;"
             "from numpy._core._multiarray_umath import __cpu_features__ as f;"
             "print(f.get('X86_V4', f.get('AVX512_SKX')), torch.backends.cpu.get_cpu_capability())")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", probe], env=_child_env(XEON_LIKE), capture_output=True, text=True,
                         check=True).stdout.split()  # fmt: skip
    assert out == ["False", "AVX2"]


@pytest.mark.womd
def test_a_pinned_eval_gives_the_same_rows_under_either_cpus_kernel_choices(womd_bank, tmp_path):
    rows = {}
    for name, outer in (("epyc", NATIVE_EPYC), ("xeon", XEON_LIKE)):
        out = tmp_path / name
        subprocess.run([sys.executable, "-m", "catbench", "eval", "--agent", "pretrained", "--bank",
                        str(womd_bank.path), "--split", "test", "--limit", "5", "--seed", "0", "--out", str(out),
                        "--quiet"], env=_child_env(outer), check=True, capture_output=True)  # fmt: skip
        rows[name] = (out / "episodes.csv").read_bytes()
        assert json.loads((out / "summary.json").read_text())["kernels"] == kernels.PINNED
    assert rows["epyc"] == rows["xeon"] and rows["epyc"].count(b"\n") == 11  # header + 5 scenes x 2 settings

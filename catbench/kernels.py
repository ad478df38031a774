"""Pinned numerical kernels: the same episode rows on any x86-64-v3 CPU (AVX2 + FMA: Intel since 2013, AMD since 2015).

numpy, OpenBLAS, MKL and ATen each pick a kernel family for the CPU at load time, and the families round
differently (docs/measured.md, "Pinned kernels"): numpy's AVX-512 `exp` / `log1p` differ from its AVX2 ones in the
last bit, OpenBLAS's SkylakeX GEMM from its Haswell GEMM, MKL's AUTO branch from its COMPATIBLE one, and ATen's
AVX-512 kernels from its AVX2 ones. A borderline episode then crashes on one CPU and not on another. `PINNED_ENV`
fixes each library's choice; the variables are read when the libraries load, so they are set before numpy or
torch is imported — by `python -m catbench` / the `catbench` script for every command that produces or verifies a
result (`pin_for_command`), and by the Table-2 sweep for its evaluation processes.

Training (`train`, `bench training`) keeps the CPU's own kernels: TD3 is matmul-bound and MKL's vendor-neutral
COMPATIBLE branch halves its speed. A run's policy file is the artefact; its evaluations run pinned. The speed
benchmarks (`bench sim`, `bench train-speed`, ...) measure the CPU's own kernels too.

This module imports nothing heavy: it runs before numpy does.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Mapping, Sequence

MODE_VAR = "CATBENCH_KERNELS"
"""`pinned` or `native` forces the mode for every command; unset (or `auto`): `pin_for_command` decides."""
PINNED = "pinned-v1"
"""The name of the pinned set, recorded in every result's provenance (`kernels`)."""
PINNED_ENV: dict[str, str] = {
    # numpy: AVX2 paths (x86-64-v3), never AVX-512. Both the numpy >= 2.4 group names and the older feature names;
    # numpy ignores names it does not dispatch.
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR AVX512F AVX512CD AVX512_KNL AVX512_KNM AVX512_SKX "
    "AVX512_CLX AVX512_CNL",
    # numpy's OpenBLAS: the Haswell (AVX2) kernels on one thread, with a fixed L2 size for its blocking.
    "OPENBLAS_CORETYPE": "Haswell",
    "OPENBLAS_NUM_THREADS": "1",
    "OPENBLAS_L2_SIZE": "512",
    # torch's MKL: COMPATIBLE is the one branch Intel documents as reproducible on non-Intel CPUs too.
    "MKL_CBWR": "COMPATIBLE",
    "MKL_NUM_THREADS": "1",
    "OMP_NUM_THREADS": "1",
    # torch's own kernels and oneDNN: AVX2.
    "ATEN_CPU_CAPABILITY": "avx2",
    "DNNL_MAX_CPU_ISA": "AVX2",
}
NATIVE_COMMANDS = (("train",), ("bench", "training"), ("bench", "sim"), ("bench", "sim-design"),
                   ("bench", "train-speed"), ("bench", "prior"))  # fmt: skip
"""Commands that keep the CPU's own kernels (training and the speed benchmarks); every other command is pinned."""
_LOADED = ("numpy", "torch", "mujoco")


def mode_for(argv: Sequence[str]) -> str:
    """`pinned` or `native` for a command line (without the program name), after `CATBENCH_KERNELS`."""
    forced = os.environ.get(MODE_VAR, "auto")
    if forced in ("pinned", "native"):
        return forced
    words = [a for a in argv if not a.startswith("-")]
    native = any(tuple(words[: len(c)]) == c for c in NATIVE_COMMANDS)
    return "native" if native else "pinned"


def pinned_environ(base: Mapping[str, str] | None = None) -> dict[str, str]:
    """`base` (default `os.environ`) with `PINNED_ENV` over it and `CATBENCH_KERNELS=pinned`: a child's environment."""
    return {**(os.environ if base is None else base), **PINNED_ENV, MODE_VAR: "pinned"}


def pin() -> None:
    """Set `PINNED_ENV` in this process; refused once numpy, torch or MuJoCo is loaded (their choice is made)."""
    loaded = [m for m in _LOADED if m in sys.modules]
    if loaded and any(os.environ.get(k) != v for k, v in PINNED_ENV.items()):
        raise RuntimeError(f"catbench.kernels.pin: {', '.join(loaded)} already loaded; pin before importing them")
    os.environ.update(PINNED_ENV)
    os.environ[MODE_VAR] = "pinned"


def pin_for_command(argv: Sequence[str]) -> str:
    """Pin the kernels unless the command keeps the CPU's own (`mode_for`); returns the mode."""
    mode = mode_for(argv)
    if mode == "pinned":
        pin()
    return mode


def active() -> str:
    """The kernels this process runs: `pinned-v1` when every pinned variable is in force, else `native`."""
    return PINNED if all(os.environ.get(k) == v for k, v in PINNED_ENV.items()) else "native"


def cpu_name() -> str:
    """The CPU's model name (Linux `/proc/cpuinfo`; else `platform.processor()`), for provenance."""
    import platform

    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"

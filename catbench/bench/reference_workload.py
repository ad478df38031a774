"""The fixed workload timed beside the benchmark's speed figures (`bench prior`, `bench generation`, `eval`), so that
a busy or different machine still gives a ratio (docs/measured.md lists both)."""

from __future__ import annotations

import time

import numpy as np

from catbench.bench.runner import one_torch_thread


def matmul_reference_ms(repeats: int = 20) -> float:
    """Median time (ms) of a chain of ten 256 x 256 float32 matrix products on one torch thread."""
    import torch

    a = torch.ones(256, 256) / 256.0
    times = []
    with one_torch_thread():
        for _ in range(repeats):
            t0 = time.perf_counter()
            x = a
            for _ in range(10):
                x = x @ a
            times.append(time.perf_counter() - t0)
    return float(np.median(times) * 1e3)

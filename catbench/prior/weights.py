"""Weights files of the prior stage's networks: one format, tensors and plain data only, written atomically.

A file is a dict `{"format", "config", "state_dict", "meta"}` saved by `torch.save` and read back with
`torch.load(weights_only=True)`, so loading a file never runs code from it.
"""

from __future__ import annotations

from pathlib import Path

import torch

from catbench.io import atomic_path


def load_record(path: str | Path, weights_format: str, what: str) -> dict:
    """The weights record at `path`; a missing file or another format raises an error naming the file."""
    path = Path(path)
    try:
        record = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no {what} weights there") from None
    if not isinstance(record, dict) or record.get("format") != weights_format:
        raise ValueError(f"{path}: field 'format' must be {weights_format!r}")
    return record


def save_record(
    path: str | Path, weights_format: str, config: dict, net: torch.nn.Module, meta: dict[str, object]
) -> Path:
    """Write a weights record atomically (temporary file, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    record = {
        "format": weights_format,
        "config": config,
        "state_dict": {k: v.detach().clone() for k, v in net.state_dict().items()},
        "meta": dict(meta),
    }
    with atomic_path(path) as tmp:
        torch.save(record, tmp)
    return path

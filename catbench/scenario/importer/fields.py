"""Field access for one ScenarioNet record, with errors that name the file and the field at fault."""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from catbench.scenario.types import ScenarioError


class RecordError(ScenarioError):
    """A source file that yields no scenario; `reason` names the field at fault."""

    def __init__(self, file: str, reason: str):
        super().__init__(f"{file}: {reason}")
        self.file = file
        self.reason = reason


def _field(container: object, key: str, path: str, file: str) -> object:
    if not isinstance(container, Mapping):
        raise RecordError(file, f"{path}: must be a dict, got {type(container).__name__}")
    if key not in container:
        raise RecordError(file, f"{path}.{key}: missing field" if path else f"{key}: missing field")
    return container[key]


def _array(value: object, path: str, file: str, dtype: type, n_frames: int, width: int | None = None) -> np.ndarray:
    """A per-frame array: [T] when `width` is None, else [T, >= width] cut to [T, width]."""
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as err:
        raise RecordError(file, f"{path}: not a numeric array ({err})") from None
    if width is None:
        arr = arr.reshape(-1) if arr.ndim == 2 and arr.shape[1] == 1 else arr
        ok = arr.shape == (n_frames,)
    else:
        ok = arr.ndim == 2 and arr.shape[0] == n_frames and arr.shape[1] >= width
    if not ok:
        want = f"[{n_frames}]" if width is None else f"[{n_frames}, >={width}]"
        raise RecordError(file, f"{path}: shape {arr.shape}, expected {want}")
    return arr if width is None else arr[:, :width]


def _finite_on_valid(arr: np.ndarray, valid: np.ndarray, path: str, file: str) -> None:
    bad = ~np.isfinite(arr[valid])
    if bad.any():
        frames = np.flatnonzero(valid)[bad.reshape(bad.shape[0], -1).any(axis=1)]
        raise RecordError(file, f"{path}: NaN or inf on {len(frames)} valid frame(s) (first: frame {frames[0]})")

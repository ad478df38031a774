"""Box sizes per agent of a window, and the repairs made to non-car-shaped or missing sizes (listed, never silent)."""

from __future__ import annotations

import numpy as np

from catbench.constants import DEFAULT_VEHICLE_HEIGHT
from catbench.scenario.types import AgentType

DEFAULT_SIZES: dict[AgentType, tuple[float, float, float]] = {
    AgentType.VEHICLE: (4.5, 2.0, DEFAULT_VEHICLE_HEIGHT),
    AgentType.PEDESTRIAN: (0.6, 0.6, 1.7),
    AgentType.CYCLIST: (1.8, 0.6, 1.7),
    AgentType.OTHER: (0.4, 0.4, 0.8),
}
"""(length, width, height) in m given to a track with no usable size on any valid frame of a window: a mid-size
car, an adult, a bicycle with its rider, a traffic cone (OTHER tracks are mostly cones and barriers). Such a
repair is listed in the manifest, so a figure that depends on it can be traced."""

_SIZE_FIELDS = ("length", "width", "height")


def _window_sizes(
    raw: np.ndarray, valid: np.ndarray, agent_type: np.ndarray, track_id: np.ndarray, scenario_id: str
) -> tuple[np.ndarray, list[dict[str, object]]]:
    """[N, 3] float32 (length, width, height) per agent of a window from its [N, T, 3] per-frame sizes, and the
    repairs made (see the module doc): bad values on valid frames are left out of the median, a size with none
    usable gets the type's default, a vehicle wider than long is turned round."""
    usable = np.isfinite(raw) & (raw > 0)
    good = valid[..., None] & usable  # [N, T, 3]
    has = good.any(axis=1)  # [N, 3]
    # An all-NaN slice would warn in nanmedian: such sizes are filled with zeros and replaced by the default.
    masked = np.where(good | ~has[:, None, :], np.where(good, raw, 0.0), np.nan)
    defaults = np.array([DEFAULT_SIZES[AgentType(t)] for t in agent_type], np.float64).reshape(-1, 3)
    size = np.where(has, np.nanmedian(masked, axis=1), defaults)
    repairs: list[dict[str, object]] = []
    n_bad = (valid[..., None] & ~usable).sum(axis=1)  # [N, 3]
    for a, k in zip(*np.nonzero(n_bad), strict=True):
        action = "median" if has[a, k] else "default"
        repairs.append(
            _repair(scenario_id, track_id[a], _SIZE_FIELDS[k], action, f"{n_bad[a, k]} of {valid[a].sum()} valid "
                    f"frames non-finite or non-positive; {action} {size[a, k]:.3g} m used")
        )  # fmt: skip
    wide = (agent_type == AgentType.VEHICLE) & (size[:, 1] > size[:, 0])
    for a in np.flatnonzero(wide):
        detail = f"median width {size[a, 1]:.3g} m > median length {size[a, 0]:.3g} m; swapped"
        repairs.append(_repair(scenario_id, track_id[a], "length/width", "swap", detail))
    size[wide, :2] = size[wide, 1::-1]
    return size.astype(np.float32), repairs


def _repair(scenario_id: str, track_id: object, field: str, action: str, detail: str) -> dict[str, object]:
    return {"scenario_id": scenario_id, "track_id": str(track_id), "field": field, "action": action, "detail": detail}

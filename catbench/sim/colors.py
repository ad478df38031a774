"""The one colour legend of videos (`catbench.sim.frames`, `catbench.render`) and scene plots
(`catbench.bench.generation.plots`), so that the opponent is the same colour in both.

Here, below both of them, because the simulator's frames and the benchmark's plots cannot import each other's stage
upwards. Colours are RGBA floats in [0, 1] (MuJoCo's form); `hex_color` gives matplotlib's.
"""

from __future__ import annotations

from collections.abc import Sequence

RGBA = tuple[float, float, float, float]

EGO: RGBA = (0.92, 0.12, 0.10, 1.0)
OPPONENT: RGBA = (1.0, 0.55, 0.0, 1.0)
VEHICLE: RGBA = (0.20, 0.42, 0.92, 1.0)
"""Other vehicles (and static objects)."""
VRU: RGBA = (0.15, 0.78, 0.30, 1.0)
"""Pedestrians and cyclists."""
OUTSIDE: RGBA = (0.62, 0.68, 0.80, 1.0)
"""Agents left out of the collision model (they can never reach the ego): drawn pale."""
CRASH: RGBA = (0.95, 0.10, 0.95, 1.0)
"""Magenta: what the ego hit, from the crash on, and the crash mark."""
ROUTE: RGBA = (1.0, 0.78, 0.74, 1.0)
"""The ego's route ahead (pale ego red) and its goal."""

LEGEND: tuple[tuple[str, RGBA], ...] = (
    ("ego", EGO),
    ("opponent", OPPONENT),
    ("vehicle", VEHICLE),
    ("ped./cyclist", VRU),
    ("out of reach", OUTSIDE),
    ("ego route/goal", ROUTE),
    ("crash", CRASH),
)
"""(name, colour) of every agent colour and mark, in the order legends list them."""


def hex_color(rgba: Sequence[float]) -> str:
    """'#rrggbb' of an RGBA colour (matplotlib's form; alpha dropped)."""
    return "#" + "".join(f"{int(round(255 * c)):02x}" for c in rgba[:3])


def rgb255(rgba: Sequence[float]) -> tuple[int, int, int]:
    """(r, g, b) in 0..255 of an RGBA colour (Pillow's form)."""
    r, g, b = (int(round(255 * c)) for c in rgba[:3])
    return r, g, b

"""Project-wide constants: the time base of every scenario and the defaults other stages share.

One module, so that a figure such as the 10 Hz frame rate is defined once (as in Waymax's `config`).
"""

from typing import Final

DT: Final = 0.1
"""Seconds between two logged frames (10 Hz)."""

N_FRAMES: Final = 91
"""Frames in one scenario window: 1 s of history, the current frame and 8 s of future."""

CURRENT_INDEX: Final = 10
"""Index of the current frame; frames 0..10 are history, 11..90 the future to predict or generate."""

N_FUTURE: Final = N_FRAMES - CURRENT_INDEX - 1
"""Future frames after the current one (80)."""

DT_TOLERANCE: Final = 1e-3
"""Largest deviation of a source frame interval from `DT` (seconds) for the scene to count as 10 Hz."""

SLOW_SPEED: Final = 0.5
"""Below this speed (m/s) a velocity direction is noise: headings are taken from the log, not from motion."""

DEFAULT_VEHICLE_HEIGHT: Final = 1.5
"""Box height (m) for agents whose height is not logged."""

SCENARIOS_ENV_VAR: Final = "CATBENCH_SCENARIOS"
"""Environment variable naming the WOMD scenes (archive, folder or imported bank)."""

DEFAULT_TEST_FRACTION: Final = 0.2
"""Fraction of source scenes held out for test where a source has no split rule of its own."""

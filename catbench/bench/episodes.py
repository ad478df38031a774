"""The on-disk episode rows: their schema (`COLUMN_TYPES`, `EVAL_COLUMNS`, `SCHEMA_VERSION`), the one converter of
older files (`upgrade`) and the typed reader every benchmark table goes through (`load_episodes`).

Every row carries the episode record's fields (`catbench.episode.ROW_COLUMNS`) after its benchmark's own columns:
`bench generation`'s attack and plan (`catbench.bench.generation.records.GENERATION_COLUMNS`), `eval`'s setting,
speeds and attack (`EVAL_COLUMNS`); `rollout --out` writes the record's fields alone. CSV has no types, so a reader
that guesses them turns an empty `crashed_with` into NaN and a column of "True"/"False" into objects.
`COLUMN_TYPES` fixes the type of every column the benchmarks write; a column it does not name keeps pandas' own
inference, so a new benchmark's extra columns still load.

Versions of `eval`'s table (a file holds no version field; its header tells them apart, `schema_version`):
1. without the attack accounting (`attack_landed`, `attacked_trajectory`, `attacked_frames`, `sc_round`);
2. (`SCHEMA_VERSION`) `EVAL_COLUMNS`.
`load_episodes` hands every table over at the current version: `upgrade` fills a version-1 table's attack columns
from what it holds.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from catbench.episode import ROW_COLUMNS
from catbench.errors import CatbenchError

if TYPE_CHECKING:
    import pandas as pd

EPISODES_FILE = "episodes.csv"
SCHEMA_VERSION = 2
"""The current version of `eval`'s episode table (module docstring)."""
ATTACK_COLUMNS = ("attack_landed", "attacked_trajectory", "attacked_frames", "sc_round")
"""`eval`'s attack accounting (`catbench.bench.evaluate`), absent from a version-1 table."""
EVAL_COLUMNS = (
    "setting", "scenario_id", "seed", "episode_seed", "crash", "mean_speed", "logged_mean_speed", "speed_ratio",
    "opponent", "fallback", *ATTACK_COLUMNS,
) + tuple(c for c in ROW_COLUMNS if c != "scenario_id")  # fmt: skip
"""Columns of `eval`'s `episodes.csv`, in order (those `catbench.leaderboard` reads among them: setting, seed, crash,
speed_ratio)."""

_BOOL = ("final", "attack_success", "adversary_crash", "fallback", "feasible", "offroad", "offroad_played",
         "crash_vehicle", "crash_vru", "crash_object", "out_of_road", "is_success", "crashed", "crash",
         "attack_landed", "adv_other_crash", "adv_other_crash_played", "wrong_way", "ego_at_fault",
         "avoidable")  # fmt: skip
_INT = ("scene_index", "round", "episode_seed", "seed", "candidate", "n_removed", "n_buffered", "first_crash_frame",
        "first_object_crash_frame", "out_of_road_frame", "frames", "spawn_overlaps", "step", "steps", "attacked_frames",
        "sc_round", "red_light")  # fmt: skip
_OPTIONAL_BOOL = ("realistic",)
"""Booleans that are empty on some rows (`realistic`: set on the judged rows only)."""
_FLOAT = ("score", "gen_time_s", "gen_cpu_s", "peak_accel", "peak_yaw_rate", "peak_curvature", "route_completion",
          "speed_ratio", "mean_speed", "logged_mean_speed", "realism_percentile")  # fmt: skip
_STR = ("scenario_id", "agent", "method", "opponent", "removed", "crashed_with", "out_of_road_cause", "setting",
        "pipeline", "policy", "attacked_trajectory", "contact", "opponent_type")  # fmt: skip

COLUMN_TYPES: dict[str, str] = {
    **{c: "bool" for c in _BOOL},
    **{c: "boolean" for c in _OPTIONAL_BOOL},
    **{c: "int64" for c in _INT},
    **{c: "float64" for c in _FLOAT},
    **{c: "string" for c in _STR},
}
"""pandas dtype of every column a catbench benchmark writes (booleans as bool, or nullable "boolean" where a row may
leave them empty; ids and lists as strings)."""

_BOOL_TEXT = {"True": True, "False": False, "true": True, "false": False, "1": True, "0": False}


def _episodes_path(path: str | Path) -> Path:
    path = Path(path)
    if path.is_dir():
        path = path / EPISODES_FILE
    if not path.is_file():
        raise CatbenchError(f"{path}: no episode table (expected a benchmark output folder or its {EPISODES_FILE})")
    return path


def _typed(frame: pd.DataFrame, column: str, dtype: str, path: Path) -> pd.Series:
    import pandas as pd

    raw = frame[column]
    if dtype == "string":
        return raw.astype("string")
    if dtype in ("bool", "boolean"):
        mapped = raw.map(_BOOL_TEXT)
        bad = raw[mapped.isna() & ((raw != "") if dtype == "boolean" else True)]
    else:
        mapped = pd.to_numeric(raw, errors="coerce")
        missing = raw.isin(("", "nan", "NaN")) if dtype == "float64" else False
        bad = raw[mapped.isna() & ~missing]
    if len(bad):
        row = int(bad.index[0])
        raise CatbenchError(f"{path}: row {row + 1}, column {column!r}: {bad.iloc[0]!r} is not {dtype}")
    return mapped.astype(dtype)


def _inferred(raw: pd.Series) -> pd.Series:
    """A column no benchmark declares: numbers where every value is one, else strings."""
    import pandas as pd

    try:
        return pd.to_numeric(raw)
    except (ValueError, TypeError):
        return raw.astype("string")


def schema_version(frame: pd.DataFrame) -> int:
    """The version of an `eval` table by its columns (module docstring); `SCHEMA_VERSION` for other tables."""
    return 1 if "setting" in frame and "attack_landed" not in frame else SCHEMA_VERSION


def upgrade(frame: pd.DataFrame) -> pd.DataFrame:
    """A typed table at `SCHEMA_VERSION`: a version-1 `eval` table gets `attack_landed` (= not fallback),
    `sc_round` (1 on safety-critical rows, as N = 1 wrote them) and `attacked_trajectory` / `attacked_frames`
    inferred from the scene's log-replay row (that code dropped a rollout of under `MIN_ROLLOUT_FRAMES` driven
    frames, and CAT then attacked the logged path); a current table is returned as it is."""
    from catbench.adversary.buffer import MIN_ROLLOUT_FRAMES
    from catbench.constants import CURRENT_INDEX

    if schema_version(frame) == SCHEMA_VERSION:
        return frame
    rows = frame.copy()
    sc = rows["setting"] == "safety_critical"
    driven = (rows[~sc].set_index("scenario_id")["frames"] - CURRENT_INDEX).clip(lower=0)
    frames = rows["scenario_id"].map(driven).fillna(-1).astype("int64")
    rows["attack_landed"] = sc & ~rows["fallback"]
    rows["attacked_trajectory"] = (sc & (frames < MIN_ROLLOUT_FRAMES)).map({True: "logged", False: "policy"})
    rows.loc[~sc, "attacked_trajectory"] = ""
    rows["attacked_trajectory"] = rows["attacked_trajectory"].astype("string")
    rows["attacked_frames"] = frames.where(sc, -1)
    rows["sc_round"] = sc.astype("int64")
    return rows


def load_episodes(path: str | Path) -> pd.DataFrame:
    """The episodes of a benchmark output folder (or of one episode CSV), one row per episode, typed by
    `COLUMN_TYPES` and at `SCHEMA_VERSION` (`upgrade`); a value that does not parse raises `CatbenchError` naming
    the file, row and column."""
    import pandas as pd

    path = _episodes_path(path)
    try:
        frame = pd.read_csv(path, dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as err:
        raise CatbenchError(f"{path}: not a CSV episode table ({err})") from None
    typed = {}
    for column in frame.columns:
        dtype = COLUMN_TYPES.get(column)
        typed[column] = _typed(frame, column, dtype, path) if dtype else _inferred(frame[column])
    return upgrade(pd.DataFrame(typed, index=frame.index))

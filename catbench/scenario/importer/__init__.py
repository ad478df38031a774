"""Import ScenarioNet / MetaDrive scenario descriptions (WOMD and other datasets) into a scenario bank.

Sources (`SceneSource`): a folder of `.pkl` files, a ScenarioNet dataset folder (`dataset_summary.pkl` lists the
scenes, `dataset_mapping.pkl` gives each file's sub-folder), a single `.pkl`, or a `.tar[.xz|.gz|.bz2]` / `.zip`
of any of these, read in one pass without unpacking to disk. Every pickle goes through the restricted unpickler.

Conversion (`convert_record`), per source scene of T frames:
- Scenes of fewer than `N_FRAMES` frames, or whose median frame interval (from `metadata["ts"]`) is not `DT`, are
  skipped with the reason. Isolated dropped frames (WOMD logs a few 0.2-0.3 s gaps) do not change the median:
  frames are indexed as 10 Hz, as the source does.
- Longer scenes are cut into windows of `N_FRAMES` frames starting every `window_stride` frames (default
  `N_FRAMES`: non-overlapping; trailing frames that fill no whole window are dropped), with ids
  `<scene>@w<start>`. A window whose SDC is not valid at its frame `CURRENT_INDEX` is skipped with the reason.
- Positions are recentred in float64 on the SDC's position at the window's current frame (kept as `offset`),
  z is dropped, then stored as float32. Headings are the logged ones, wrapped: a heading is never derived
  from the velocity (whose direction is noise below `SLOW_SPEED`); where a source has no velocity, it is
  derived from positions on consecutive valid frames. Invalid frames stay invalid and are zeroed, never
  interpolated. Agents with no valid frame in the window are left out.
- Box sizes: WOMD logs length/width/height per frame and a third of its tracks vary within the track (by up to
  10 m, estimation glitches), so each agent gets the median over its valid frames of the window. Other
  ScenarioNet converters write boxes that are not car-shaped; they are repaired, and every repair is listed per
  scenario (`Converted.repairs`, the manifest's `repairs`), never silently: a non-finite or non-positive size on
  a valid frame is left out of the median (the track's valid median stands in for it; `DEFAULT_SIZES` of the
  type where no frame is valid), and a vehicle whose median width exceeds its median length has the two swapped
  (a car 1.7 m long and 4.1 m wide would otherwise drive sideways).
- Agent types VEHICLE / PEDESTRIAN / CYCLIST keep theirs; every other type (cones, barriers, UNSET ...) is OTHER.
- Adversary: the first of `metadata["objects_of_interest"]` other than the SDC that is a vehicle valid at the
  current frame; else the rule "closest_to_sdc_path" documented on `Scenario`. Never an OTHER track (a cone or
  barrier, which the env reports as `crash_object`, not as a vehicle crash).
- Map: lanes (per-side half-widths, 0 = unknown and implausible values become NaN, see `MAX_LANE_HALF_WIDTH`;
  speed limit in m/s, 0 = unknown becomes NaN; entry/exit/neighbour links mapped from source ids to feature
  indices, links to ids that are not lanes of this map dropped), road lines, road edges (a ROAD_EDGE_SIDEWALK
  polygon becomes a closed ROAD_EDGE_UNKNOWN ring), crosswalk / speed bump / driveway polygons, stop signs as one
  point. Unknown feature types and features without points are left out. What a map lacks altogether (road edges,
  lane widths where a lane has a polygon, entry/exit links, neighbours) is derived from the lanes' geometry and
  listed per scenario (`Converted.derived`, the manifest's `derived`; see `derive`); WOMD maps lack none of it.
- Traffic lights: controlled lane as a feature index (-1 if not in the map), stop point (the lane's first point
  where the source gives none), per-frame `LaneState` from "LANE_STATE_*" strings, the Waymo integer codes 0..8,
  or MetaDrive's "TRAFFIC_LIGHT_GREEN/YELLOW/RED/UNKNOWN"; anything else (None: not observed) is UNKNOWN.

Bank (`import_scenes`): bad files are listed in `skipped` with the field at fault and the rest kept; scene ids met
in several files are kept once (the first file in natural order) and listed in `duplicates`; splits follow
`split_rule` (see `SPLIT_RULES`).
"""

from catbench.scenario.importer.convert import Converted, convert_record
from catbench.scenario.importer.fields import RecordError
from catbench.scenario.importer.repairs import DEFAULT_SIZES
from catbench.scenario.importer.roadmap import MAX_LANE_HALF_WIDTH, MPH
from catbench.scenario.importer.sources import MAPPING_FILE, SUMMARY_FILE, SceneSource, iter_source_records, natural_key
from catbench.scenario.importer.writer import (
    CAT500_FILES,
    CAT500_TRAIN_FILES,
    SPLIT_RULES,
    import_scenes,
    resolve_split_rule,
)

__all__ = [
    "CAT500_FILES",
    "CAT500_TRAIN_FILES",
    "DEFAULT_SIZES",
    "MAPPING_FILE",
    "MAX_LANE_HALF_WIDTH",
    "MPH",
    "SPLIT_RULES",
    "SUMMARY_FILE",
    "Converted",
    "RecordError",
    "SceneSource",
    "convert_record",
    "import_scenes",
    "iter_source_records",
    "natural_key",
    "resolve_split_rule",
]

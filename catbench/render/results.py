"""Videos of the first N episodes of a results folder (`bench generation --videos N`, `eval --videos N`).

Each episode is re-run from the folder's seeds (`run.json`, `episodes.csv`) and its outcome compared with the
row the benchmark wrote, so a video that does not show the judged episode says so. Bad items (a scene missing
from the bank, a generator that fails) are skipped and reported; the others are still written.
"""

from __future__ import annotations

import csv
import json
from dataclasses import dataclass
from pathlib import Path

from catbench.errors import CatbenchError
from catbench.render.episode import EpisodeSpec, render_episode
from catbench.scenario.bank import Bank
from catbench.sim.frames import RenderConfig

VIDEOS = "videos"


@dataclass(frozen=True)
class VideoReport:
    """One requested video: where it went, whether its episode matched the benchmark's row, or why it failed."""

    scenario_id: str
    agent: str
    method: str
    path: Path | None
    matches: bool
    problem: str = ""


def _judged_rows(results: Path) -> list[dict[str, str]]:
    path = results / "episodes.csv"
    if not path.exists():
        raise CatbenchError(f"{path}: missing (not a generation results folder?)")
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for field in ("scenario_id", "agent", "method", "final", "first_crash_frame", "crashed_with"):
        if rows and field not in rows[0]:
            raise CatbenchError(f"{path}: no column {field!r}")
    return [r for r in rows if r["final"] == "True"]


def _record(path: Path, bank: Bank) -> dict:
    """A results folder's JSON record (`run.json`, `summary.json`), refused unless it names `bank`."""
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError) as err:
        raise CatbenchError(f"{path}: unreadable ({err})") from None
    if record.get("bank_sha256") != bank.sha256:
        raise CatbenchError(f"{path}: field 'bank_sha256' names another bank than {bank.path}")
    return record


def _name(*parts: str) -> str:
    return "".join(c if c.isalnum() or c in "-_.@" else "_" for c in ".".join(parts))


def render_specs(
    bank: Bank,
    items: list[tuple[EpisodeSpec, dict[str, str], str]],
    out: Path,
    config: RenderConfig | None = None,
    progress: bool = False,
) -> list[VideoReport]:
    """Render each (spec, its results row, file stem) to `out/<stem>.mp4` and compare the re-run's crash
    (frame and agents hit) with the row's `first_crash_frame` / `crashed_with`; failures are reported, not raised."""
    reports = []
    for spec, row, stem in items:
        label = spec.generator or "logged"
        try:
            result = render_episode(bank, spec, out / f"{stem}.mp4", config, progress=progress)
        except (CatbenchError, ValueError, OSError) as err:
            reports.append(VideoReport(spec.scenario_id, spec.agent, label, None, False, str(err)))
            continue
        got = result.rows[-1]
        want = (int(row["first_crash_frame"]), row["crashed_with"])
        have = (got.first_crash_frame, ";".join(got.crashed_with))
        problem = "" if have == want else f"re-run gave crash (frame, agents) {have}, the results have {want}"
        reports.append(VideoReport(spec.scenario_id, spec.agent, label, result.path, not problem, problem))
    return reports


def _generation_items(results: Path, n: int, bank: Bank) -> list:
    """A `bench generation` folder's first `n` judged episodes (`episodes.csv` order)."""
    manifest = _record(results / "run.json", bank)
    items = []
    for row in _judged_rows(results)[: max(n, 0)]:
        sid, agent, method = row["scenario_id"], row["agent"], row["method"]
        spec = EpisodeSpec(sid, agent, method, int(manifest["seed"]), dict(manifest.get("drive") or {}))
        items.append((spec, row, _name(sid, agent, method)))
    return items


def _eval_items(results: Path, n: int, bank: Bank) -> list:
    """An `eval --out` folder's first `n` episodes (`episodes.csv` order: per scene the logged episode, then the
    safety-critical one)."""
    path = results / "summary.json"
    record = _record(path, bank)
    agent = record.get("policy") or record.get("agent")
    if not agent:
        raise CatbenchError(f"{path}: names neither 'policy' nor 'agent'")
    with open(results / "episodes.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))[: max(n, 0)]
    items = []
    for row in rows:
        generator = None if row["setting"] == "log_replay" else "cat1"
        spec = EpisodeSpec(row["scenario_id"], agent, generator, int(row["seed"]), seeds="eval")
        items.append((spec, row, _name(row["scenario_id"], row["setting"])))
    return items


def render_results(
    results: str | Path,
    n: int,
    bank: Bank,
    config: RenderConfig | None = None,
    out: str | Path | None = None,
    progress: bool = False,
) -> list[VideoReport]:
    """Render the first `n` episodes of a results folder to `out` (default `results/videos/`): of a `bench
    generation` folder (it holds `run.json`) its judged episodes, `<scene>.<agent>.<method>.mp4` (+ .json) each; of
    an `eval --out` folder its episodes, `<scene>.<setting>.mp4` each."""
    results = Path(results)
    is_eval = not (results / "run.json").exists() and (results / "summary.json").exists()
    items = (_eval_items if is_eval else _generation_items)(results, n, bank)
    return render_specs(bank, items, Path(out) if out is not None else results / VIDEOS, config, progress)

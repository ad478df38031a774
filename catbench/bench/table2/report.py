"""The Table-2 sweep's report: `summary.json` (per pipeline the seeds' figures with intervals, the per-episode
analysis of `catbench.bench.table2.analysis`), `table.md` and `curves.png`, from finished run records; and the
baseline sweep a sweep is read against."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from catbench.bench.stats import seed_spread
from catbench.bench.table2.analysis import (
    FAMILIES_V2,
    GROWTH_EARLY_END,
    analyse,
    attack_markdown,
    contrasts_markdown,
    gap_growth,
    growth_markdown,
    versus_baseline,
    versus_markdown,
)
from catbench.bench.table2.config import LAST_EVALS, METRICS, PAPER_TABLE2, SweepConfig
from catbench.errors import CatbenchError
from catbench.scenario.bank import Bank


@dataclass(frozen=True)
class Baseline:
    """A finished sweep to read this one against (`load_baseline`): its folder, training loop and run records."""

    path: Path
    loop: str
    runs: list[dict[str, Any]]


def load_baseline(path: str | Path, config: SweepConfig, bank: Bank) -> Baseline:
    """The finished runs of a baseline sweep folder (a sweep's `--out`, or its committed `leaderboard/results/<table>/`)
    whose settings (`sweep.json`) are this sweep's but for the training loop; bad folders raise naming the file."""
    path = Path(path)
    manifest = path / "sweep.json"
    try:
        before = json.loads(manifest.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise CatbenchError(f"--baseline {path}: no sweep here (no sweep.json)") from None
    except (OSError, ValueError) as e:
        raise CatbenchError(f"--baseline {manifest}: cannot read it as JSON ({e})") from None
    if not isinstance(before, dict):
        raise CatbenchError(f"--baseline {manifest}: not a sweep manifest (a JSON object)")
    mine = config.manifest(bank)
    diff = sorted(k for k in mine if k != "loop" and before.get(k) != mine[k])
    if diff:
        raise CatbenchError(f"--baseline {manifest}: other settings than this sweep ({', '.join(diff)})")
    runs = []
    for done in sorted(path.glob("runs/*/done.json")):
        try:
            run = json.loads(done.read_text(encoding="utf-8"))
        except (OSError, ValueError) as e:
            raise CatbenchError(f"--baseline {done}: cannot read it as JSON ({e})") from None
        if not isinstance(run, dict) or not {"pipeline", "seed", "evals"} <= run.keys():
            raise CatbenchError(f"--baseline {done}: not a run record (pipeline, seed, evals)")
        runs.append(run)
    if not runs:
        raise CatbenchError(f"--baseline {path}: no finished run (runs/*/done.json)")
    return Baseline(path, str(before.get("loop")), runs)


def write_report(runs: Sequence[Mapping[str, Any]], missing: Sequence[str], config: SweepConfig, bank: Bank,
                 out: Path, provenance: Mapping[str, Any],
                 baseline: Baseline | None = None) -> dict[str, Any]:  # fmt: skip
    from catbench.bench.generation import nan_to_none
    from catbench.io import write_atomic

    summary = aggregate(runs, config, bank, provenance, out)
    if baseline is not None:
        versus = versus_baseline(runs, out, baseline.runs, baseline.path, config.steps, summary.get("contrasts", {}))
        summary["versus_baseline"] = {"path": str(baseline.path), "loop": baseline.loop, **(versus or {})}
    summary["missing_runs"] = list(missing)
    write_atomic(out / "summary.json", (json.dumps(nan_to_none(summary), indent=1) + "\n").encode())
    write_atomic(out / "table.md", table_markdown(summary).encode())
    plot_curves(runs, config, out / "curves.png")
    return summary


# ---------------------------------------------------------------------- aggregation
def run_figures(run: Mapping[str, Any], last_evals: int = LAST_EVALS) -> dict[str, dict[str, float]]:
    """{setting: {metric: mean over the run's last `last_evals` evaluations}}."""
    from catbench.bench.evaluate import SETTINGS

    evals = sorted(run["evals"], key=lambda r: r["step"])[-last_evals:]
    out: dict[str, dict[str, float]] = {}
    for setting in SETTINGS:
        out[setting] = {}
        for metric in METRICS:
            values = [e["summary"][setting][metric]["value"] for e in evals]
            values = [v for v in values if v is not None]
            out[setting][metric] = float(np.mean(values)) if values else math.nan
    return out


def _stat(per_seed: Mapping[str, float]) -> dict[str, Any]:
    """`seed_spread` of the runs' figures (sample std, t interval of the mean, IQM) and the figures by seed."""
    return {**seed_spread(list(per_seed.values())), "per_seed": dict(per_seed)}


def aggregate(runs: Sequence[Mapping[str, Any]], config: SweepConfig, bank: Bank,
              provenance: Mapping[str, Any], out: Path | None = None) -> dict[str, Any]:  # fmt: skip
    """The `summary.json` contract: per pipeline the seeds' mean, sample std, interval and values of each run's
    figures; with the sweep folder `out`, the per-episode analysis (`catbench.bench.table2.analysis.analyse`): attack
    accounting, bootstrap intervals and the pre-registered `contrasts`."""
    from catbench.bench.evaluate import SETTINGS

    pipelines: dict[str, Any] = {}
    for pipeline in config.pipelines:
        mine = sorted((r for r in runs if r["pipeline"] == pipeline), key=lambda r: r["seed"])
        if not mine:
            continue
        figures = {str(r["seed"]): run_figures(r, config.last_evals) for r in mine}
        walls = [r["metadata"]["wall_s"] / r["metadata"]["steps"] for r in mine]
        rates = [r["metadata"]["steps_per_s"] for r in mine]
        settings = {
            s: {m: _stat({seed: f[s][m] for seed, f in figures.items()}) for m in METRICS} for s in SETTINGS
        }
        pipelines[pipeline] = {
            "n_runs": len(mine),
            "seeds": [int(r["seed"]) for r in mine],
            "wall_s_per_step": float(np.mean(walls)),
            "env_steps_per_s": float(np.mean(rates)),
            "steps": [int(r["metadata"]["steps"]) for r in mine],
            "wall_s": [float(r["metadata"]["wall_s"]) for r in mine],
            "n_evals": [len(r["evals"]) for r in mine],
            "settings": settings,
        }
    summary: dict[str, Any] = {
        "protocol": config.protocol,
        "bank_sha256": bank.sha256,
        "steps": config.steps,
        "eval_every": config.eval_every,
        "seeds": sorted({int(r["seed"]) for r in runs}),
        "pipelines": pipelines,
    }
    if "replay" in pipelines and "closed_loop" in pipelines:
        summary["closed_loop_wall_per_step_vs_replay"] = (
            pipelines["closed_loop"]["wall_s_per_step"] / pipelines["replay"]["wall_s_per_step"]
        )
    if out is not None:
        families = FAMILIES_V2 if config.protocol.split("+")[0] == "cpu-v2" else None
        analysis = analyse(runs, Path(out), config.last_evals, config.steps, families)
        for name, extra in analysis["pipelines"].items():
            pipelines[name].update(extra)
        summary["contrasts"] = analysis["contrasts"]
        summary["runs_without_episode_rows"] = analysis["without_rows"]
        if config.steps > GROWTH_EARLY_END:
            summary["growth"] = gap_growth(runs, Path(out), config.last_evals, config.steps)
    summary["eval"] = {"split": config.eval_split, "limit": config.eval_limit, "last_evals": config.last_evals,
                       "steps": list(config.eval_steps())}  # fmt: skip
    summary["training"] = {"update": config.update, "loop": config.loop, "workers": config.workers,
                           "executor": config.executor}  # fmt: skip
    summary["provenance"] = dict(provenance)  # the report's; each run's own commit is in `run_git_shas`
    summary["run_git_shas"] = sorted({str(r["metadata"].get("git_sha")) for r in runs})
    design = config.design()
    if design is not None:
        summary["design"] = {p: list(seeds) for p, seeds in design.items()}
    return summary


def _pct(stat: Mapping[str, Any]) -> str:
    """"mean ± sd [95 % CI of the mean]" in per cent; one seed: its value."""
    text = f"{100 * stat['mean']:.1f}"
    if stat.get("n", len(stat["per_seed"])) < 2 or not math.isfinite(stat["std"]):
        return text
    lo, hi = stat["ci95"]
    return f"{text} ± {100 * stat['std']:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def table_markdown(summary: Mapping[str, Any]) -> str:
    """Table-2-shaped: route completion / crash rate per pipeline and setting (mean ± sample sd [95 % interval of
    the mean] over seeds, %), the paper's numbers beside them; then the attack accounting and the contrasts."""
    from catbench.train.pipelines import PIPELINES

    labels = {name: entry.title for name, entry in PIPELINES.items()}
    lines = [
        f"Protocol {summary['protocol']}: {summary['steps']} env steps per run, evaluation every "
        f"{summary['eval_every']} on split {summary['eval']['split']}, seeds {summary['seeds']}; each run's figure "
        f"is the mean of its last {summary['eval']['last_evals']} evaluations, then mean ± sample sd (ddof 1) "
        "[t-based 95 % interval of the mean] over seeds (%; one seed: its value). Runs trained from commit "
        + ", ".join(sha[:7] for sha in summary.get("run_git_shas", [])) + ".",
        "",
        "| Pipeline | Seeds | Log replay: route completion | crash rate | Safety-critical: route completion "
        "| crash rate | Paper (log / safety-critical: RC, CR) |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, p in summary["pipelines"].items():
        lr, sc = p["settings"]["log_replay"], p["settings"]["safety_critical"]
        paper = PAPER_TABLE2.get(name)
        ref = (f"{paper['log_replay'][0]} / {paper['log_replay'][1]}; {paper['safety_critical'][0]} / "
               f"{paper['safety_critical'][1]}") if paper else ""  # fmt: skip
        lines.append(
            f"| {labels.get(name, name)} | {', '.join(map(str, p['seeds']))} | {_pct(lr['route_completion'])} | "
            f"{_pct(lr['crash_rate'])} | "
            f"{_pct(sc['route_completion'])} | {_pct(sc['crash_rate'])} | {ref} |"
        )
    if any("attack" in p for p in summary["pipelines"].values()):
        lines += ["", *attack_markdown({k: p for k, p in summary["pipelines"].items() if "attack" in p})]
    if any(summary.get("contrasts", {}).values()):
        lines += ["", *contrasts_markdown(summary["contrasts"])]
    if summary.get("growth"):
        lines += ["", *growth_markdown(summary["growth"])]
    versus = summary.get("versus_baseline", {})
    if versus.get("holm"):
        lines += ["", *versus_markdown(versus, f"{versus['path']} (loop {versus['loop']})")]
    if summary.get("missing_runs"):
        lines += ["", f"Not finished (left out): {', '.join(summary['missing_runs'])}."]
    return "\n".join(lines) + "\n"


def plot_curves(runs: Sequence[Mapping[str, Any]], config: SweepConfig, path: Path) -> None:
    """Route completion and crash rate (%, as the tables) against steps, both settings, one line per pipeline (mean
    over seeds) with the seeds' min-max shaded; written atomically."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from catbench.bench.evaluate import SETTINGS
    from catbench.io import write_atomic

    fig, axes = plt.subplots(2, 2, figsize=(10, 7), sharex=True)
    for col, setting in enumerate(SETTINGS):
        for row, metric in enumerate(("route_completion", "crash_rate")):
            ax = axes[row][col]
            for pipeline in config.pipelines:
                series = [{e["step"]: e["summary"][setting][metric]["value"] for e in r["evals"]}
                          for r in runs if r["pipeline"] == pipeline]  # fmt: skip
                steps = sorted(set.intersection(*(set(s) for s in series))) if series else []
                if not steps:
                    continue
                values = np.array([[s[k] if s[k] is not None else np.nan for k in steps] for s in series], float)
                values *= 100.0
                ax.plot(steps, np.nanmean(values, 0), label=pipeline)
                ax.fill_between(steps, np.nanmin(values, 0), np.nanmax(values, 0), alpha=0.2)
            ax.set_title(f"{setting.replace('_', ' ')}: {metric.replace('_', ' ')}")
            ax.set_xlabel("env steps")
            ax.set_ylabel("%")
            ax.grid(alpha=0.3)
    axes[0][0].legend()
    fig.tight_layout()
    blob = io.BytesIO()
    fig.savefig(blob, format="png", dpi=100)
    plt.close(fig)
    write_atomic(path, blob.getvalue())

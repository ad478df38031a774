"""Table 2 as a measurement: per-(seed, scene) values from every run's episode rows, the pre-registered paired
contrasts, and the attack accounting of the safety-critical setting (the README's "Pre-registered contrasts").

A run's value on a scene is the mean over its last `LAST_EVALS` evaluations that kept per-episode rows
(`runs/<run>/evals/step_<step>.csv.gz`, or the final evaluation's `eval/episodes.csv` for runs recorded before every
evaluation kept its rows); `evals_with_rows` says how many each run had. Each contrast pairs two pipelines on the same
seed and scene (`catbench.bench.stats.paired_contrast`); the crash-rate p-values are Holm-adjusted over all contrasts
and settings, and a contrast is a `difference` when the adjusted p-value is below 0.05, else `not resolved`.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from catbench.bench.metrics import RATES, count_ci
from catbench.bench.stats import holm, paired_contrast, seed_spread, spread_text, stratified_bootstrap_ci

CONTRASTS = (("closed_loop", "replay"), ("closed_loop", "rule"), ("closed_loop", "open_loop"), ("rule", "replay"))
"""The pre-registered contrasts, A − B (README: fixed before seeds 3 and 4 were trained)."""
FAMILIES_V2 = {
    "primary": (("closed_loop", "replay"),),
    "secondary": (("closed_loop", "rule"), ("closed_loop", "open_loop"), ("rule", "replay")),
}
"""Table 2 v2's pre-registered families (README, "Table 2 v2"): Holm within each, over both settings."""
CONTRAST_METRICS = {"crash_rate": RATES["crash_rate"], "route_completion": "route_completion"}
"""Summary metric -> episode column; only the crash rate is tested (route completion is reported beside it)."""
ALPHA = 0.05
ATTACK_RATES = ("attack_landed_rate", "crash_rate_landed", "crash_rate_fallback")
ANALYSIS_SEED = 0
EARLY_FRAMES = 10
"""A crash in an episode's first second: its first 10 decisions of 0.1 s (docs/env.md)."""
GROWTH_CONTRAST = ("closed_loop", "replay")
GROWTH_EARLY_END = 150_000
"""The longer runs are read at their end and at the committed protocol's length (README, pre-registered)."""
EVAL_EPISODES_DIR = "evals"
"""Per run, `evals/step_<step>.csv.gz`: every evaluation's per-episode rows (`catbench.bench.evaluate`'s columns)."""


def run_name(pipeline: str, seed: int) -> str:
    """A sweep run's folder name under `runs/`."""
    return f"{pipeline}-s{seed}"


def eval_episodes_path(run_dir: Path, step: int) -> Path:
    """Where a run keeps the per-episode rows of its evaluation at `step` (gzip-compressed `episodes.csv`)."""
    return Path(run_dir) / EVAL_EPISODES_DIR / f"step_{int(step):09d}.csv.gz"


def run_rows(run_dir: Path, steps: Sequence[int], final_step: int):
    """(the episode rows of the evaluations at `steps` that kept them, with a `step` column; how many had rows)."""
    import pandas as pd

    from catbench.bench.episodes import load_episodes

    frames = []
    for step in steps:
        path = eval_episodes_path(run_dir, step)
        if not path.is_file() and step == final_step:
            path = run_dir / "eval" / "episodes.csv"
        if path.is_file():
            frames.append(load_episodes(path).assign(step=step))
    return (pd.concat(frames, ignore_index=True) if frames else None), len(frames)


def scene_matrix(rows_by_seed: Mapping[int, Any], setting: str, column: str, scenes: Sequence[str]) -> np.ndarray:
    """[seeds, scenes] mean of `column` per (seed, scene) over the rows' evaluations; NaN where a scene has none."""
    out = np.full((len(rows_by_seed), len(scenes)), np.nan)
    where = {s: j for j, s in enumerate(scenes)}
    for i, rows in enumerate(rows_by_seed.values()):
        mine = rows[rows["setting"] == setting]
        means = mine.groupby("scenario_id")[column].mean()
        for scene, value in means.items():
            if scene in where:
                out[i, where[scene]] = float(value)
    return out


def attack_figures(rows_by_seed: Mapping[int, Any]) -> dict[str, Any]:
    """Per seed `catbench.bench.evaluate.attack_summary` of the safety-critical rows of the run's last evaluations
    (attack landed, crash where it landed and where CAT fell back), then `seed_spread` over seeds."""
    from catbench.bench.evaluate import attack_summary  # here: the env behind it is not needed by `--help`

    per_seed: dict[str, dict[str, float]] = {k: {} for k in ATTACK_RATES}
    logged = 0
    for seed, rows in rows_by_seed.items():
        summary = attack_summary(rows[rows["setting"] == "safety_critical"].to_dict("records"))
        logged += summary["n_attacked_logged"]
        for k in ATTACK_RATES:
            per_seed[k][str(seed)] = summary[k]["value"]
    out: dict[str, Any] = {k: {**seed_spread(list(v.values())), "per_seed": v} for k, v in per_seed.items()}
    out["n_attacked_logged"] = logged
    out["fallback_crashes"] = fallback_crashes(rows_by_seed)
    return out


def fallback_crashes(rows_by_seed: Mapping[int, Any]) -> dict[str, Any]:
    """What the safety-critical crashes where CAT fell back (no candidate collided, so the opponent replays its log)
    were, pooled over seeds and evaluations: the share that hit the opponent and the share in the episode's first
    second (`first_crash_frame` < `EARLY_FRAMES`), each with its Wilson 95 % interval (`count_ci`)."""
    n = with_opponent = early = 0
    for rows in rows_by_seed.values():
        crashed = rows[(rows["setting"] == "safety_critical") & ~rows["attack_landed"].astype(bool)
                       & rows["crash"].astype(bool)]  # fmt: skip
        n += len(crashed)
        hits = zip(crashed["opponent"].astype(str), crashed["crashed_with"].fillna("").astype(str), strict=True)
        with_opponent += sum(opponent in hit.split(";") for opponent, hit in hits)
        early += int(crashed["first_crash_frame"].between(0, EARLY_FRAMES - 1).sum())
    return {"n": n, "with_opponent": count_ci(with_opponent, n), "first_second": count_ci(early, n)}


Rows = dict[str, dict[int, Any]]
"""Episode rows per pipeline and seed."""


def _window_rows(runs: Sequence[Mapping[str, Any]], out: Path, pick: Callable[[list[int]], list[int]],
                 final_step: int) -> tuple[Rows, dict[str, dict[str, int]], list[str]]:  # fmt: skip
    """(rows per pipeline and seed, evaluations with rows per run, runs without rows) of the evaluations `pick`
    chooses from each run's sorted evaluation steps."""
    rows: dict[str, dict[int, Any]] = {}
    evals_with_rows: dict[str, dict[str, int]] = {}
    without = []
    for run in sorted(runs, key=lambda r: (r["pipeline"], r["seed"])):
        steps = pick(sorted(e["step"] for e in run["evals"]))
        frame, n = run_rows(out / "runs" / run_name(run["pipeline"], run["seed"]), steps, final_step)
        if frame is None:
            without.append(run_name(run["pipeline"], run["seed"]))
            continue
        rows.setdefault(run["pipeline"], {})[int(run["seed"])] = frame
        evals_with_rows.setdefault(run["pipeline"], {})[str(run["seed"])] = n
    return rows, evals_with_rows, without


def _scenes(rows: Mapping[str, Mapping[int, Any]]) -> list[str]:
    return sorted({s for by_seed in rows.values() for f in by_seed.values() for s in f["scenario_id"]})


def analyse(runs: Sequence[Mapping[str, Any]], out: Path, last_evals: int, final_step: int,
            families: Mapping[str, Sequence[tuple[str, str]]] | None = None) -> dict[str, Any]:  # fmt: skip
    """{"pipelines": {name: {"evals_with_rows", "attack", "bootstrap_ci95"}}, "contrasts": ...} from the runs' rows
    (`contrasts`, with `families` when given); runs without rows are left out (and listed under `without_rows`)."""
    rows, evals_with_rows, without = _window_rows(runs, out, lambda steps: steps[-last_evals:], final_step)
    scenes = _scenes(rows)
    pipelines = {}
    for name, by_seed in rows.items():
        rng = np.random.default_rng(np.random.SeedSequence(ANALYSIS_SEED, spawn_key=(len(name),)))
        pipelines[name] = {
            "evals_with_rows": evals_with_rows[name],
            "attack": attack_figures(by_seed),
            "bootstrap_ci95": {
                s: {
                    m: stratified_bootstrap_ci(scene_matrix(by_seed, s, c, scenes), rng)
                    for m, c in CONTRAST_METRICS.items()
                }
                for s in ("log_replay", "safety_critical")
            },  # fmt: skip
        }
    return {"pipelines": pipelines, "contrasts": contrasts(rows, scenes, families), "without_rows": without}


def gap_growth(runs: Sequence[Mapping[str, Any]], out: Path, last_evals: int, final_step: int,
               early_end: int = GROWTH_EARLY_END) -> dict[str, Any] | None:  # fmt: skip
    """The README's reading of the longer runs: closed-loop − replay (crash rate, points) on the last `last_evals`
    evaluations ("late"), on the `last_evals` evaluations up to `early_end` ("early"), and "growth", each (seed,
    scene) pair's late minus early difference, with the two-way bootstrap; None without both pipelines' rows."""
    a, b = GROWTH_CONTRAST
    late, _, _ = _window_rows(runs, out, lambda steps: steps[-last_evals:], final_step)
    early, _, _ = _window_rows(runs, out, lambda st: [s for s in st if s <= early_end][-last_evals:], final_step)
    if not all(p in w for p in (a, b) for w in (late, early)):
        return None
    seeds = sorted(set(late[a]) & set(late[b]) & set(early[a]) & set(early[b]))
    scenes = _scenes({p: w[p] for w in (late, early) for p in (a, b)})
    result: dict[str, Any] = {"a": a, "b": b, "seeds": seeds, "early_end": early_end, "last_evals": last_evals}
    for setting in ("log_replay", "safety_critical"):
        m = {(w, p): scene_matrix({s: rows[p][s] for s in seeds}, setting, "crash", scenes)
             for w, rows in (("late", late), ("early", early)) for p in (a, b)}  # fmt: skip
        rng = np.random.default_rng(np.random.SeedSequence(ANALYSIS_SEED))
        result[setting] = {
            "late": paired_contrast(m["late", a], m["late", b], rng),
            "early": paired_contrast(m["early", a], m["early", b], rng),
            "growth": paired_contrast(m["late", a] - m["late", b], m["early", a] - m["early", b], rng),
        }
    return result


def growth_markdown(growth: Mapping[str, Any]) -> list[str]:
    """The gap-growth table under the longer runs' Table 2."""
    lines = [
        f"Closed-loop − replay, crash rate (points, paired by seed and scene; seeds {growth['seeds']}): on the last "
        f"{growth['last_evals']} evaluations (late), on the {growth['last_evals']} up to {growth['early_end']} steps "
        "(early), and late − early (growth); two-way bootstrap 95 % intervals.",
        "",
        "| Setting | Early [95 % CI] | Late [95 % CI] | Growth [95 % CI] | p (growth) | p flip seeds (growth) |",
        "|---|---|---|---|---|---|",
    ]
    for setting in ("log_replay", "safety_critical"):
        g = growth[setting]
        cells = [f"{_points(g[k]['difference'])} [{_points(g[k]['ci95'][0])}, {_points(g[k]['ci95'][1])}]"
                 for k in ("early", "late", "growth")]  # fmt: skip
        p, flip = _p(g["growth"]["p_value"]), _p(g["growth"]["p_sign_flip_seeds"])
        lines.append(f"| {setting.replace('_', ' ')} | {' | '.join(cells)} | {p} | {flip} |")
    return lines


def versus_baseline(runs: Sequence[Mapping[str, Any]], out: Path, baseline_runs: Sequence[Mapping[str, Any]],
                    baseline_out: Path, final_step: int,
                    contrasts_: Mapping[str, Any]) -> dict[str, Any] | None:  # fmt: skip
    """The release-loop ablation's pre-registered reading (docs/training.md, "Pre-registered readings"): on the final
    evaluation of this sweep and of a baseline sweep of the same protocol, closed-loop − replay here minus the same
    there, each (seed, scene) pair's difference of differences ("gap"), and each pipeline here − there; Holm over
    this sweep's closed-loop − replay crash-rate tests (`contrasts_`) and the gap tests. None without both sides'
    rows of both pipelines."""
    a, b = GROWTH_CONTRAST
    sides = {w: _window_rows(r, o, lambda steps: steps[-1:], final_step)[0]
             for w, r, o in (("mine", runs, out), ("base", baseline_runs, baseline_out))}  # fmt: skip
    if not all(p in rows for p in (a, b) for rows in sides.values()):
        return None
    seeds = sorted(set.intersection(*(set(rows[p]) for p in (a, b) for rows in sides.values())))
    if not seeds:
        return None
    scenes = _scenes({f"{w}-{p}": rows[p] for w, rows in sides.items() for p in (a, b)})
    result: dict[str, Any] = {"a": a, "b": b, "seeds": seeds, "step": final_step}
    for setting in ("log_replay", "safety_critical"):
        m = {(w, p, c): scene_matrix({s: rows[p][s] for s in seeds}, setting, c, scenes)
             for w, rows in sides.items() for p in (a, b) for c in ("crash", "route_completion")}  # fmt: skip
        rng = np.random.default_rng(np.random.SeedSequence(ANALYSIS_SEED))
        gap = paired_contrast(m["mine", a, "crash"] - m["mine", b, "crash"],
                              m["base", a, "crash"] - m["base", b, "crash"], rng)  # fmt: skip
        per_pipeline = {p: {metric: paired_contrast(m["mine", p, c], m["base", p, c], rng)
                            for metric, c in CONTRAST_METRICS.items()} for p in (a, b)}  # fmt: skip
        result[setting] = {"gap": gap, "pipelines": per_pipeline}
    tests = [(s, "contrast", contrasts_[s][f"{a}-{b}"]["crash_rate"]["p_value"])
             for s in ("log_replay", "safety_critical") if f"{a}-{b}" in contrasts_.get(s, {})]  # fmt: skip
    tests += [(s, "gap", result[s]["gap"]["p_value"]) for s in ("log_replay", "safety_critical")]
    adjusted = holm([p for _, _, p in tests])
    result["holm"] = [{"setting": s, "reading": k, "p_value": p, "p_holm": h,
                       "decision": "difference" if h < ALPHA else "not resolved"}
                      for (s, k, p), h in zip(tests, adjusted, strict=True)]  # fmt: skip
    return result


def versus_markdown(versus: Mapping[str, Any], baseline: str) -> list[str]:
    """The ablation's reading under its Table 2: gap and per-pipeline differences, then the Holm-adjusted tests."""
    a, b = versus["a"], versus["b"]
    lines = [
        f"Against the baseline sweep {baseline} (same seeds {versus['seeds']}, both on the {versus['step']}-step "
        "evaluation; crash rate, points, paired by seed and scene, two-way bootstrap 95 % intervals): this sweep's "
        f"{a} − {b} minus the baseline's (gap), and each pipeline this − baseline.",
        "",
        f"| Setting | Gap [95 % CI] | p (gap) | p flip seeds (gap) | {a} [95 % CI] | {b} [95 % CI] "
        "| Route completion (a / b) |",
        "|---|---|---|---|---|---|---|",
    ]
    for setting in ("log_replay", "safety_critical"):
        v = versus[setting]
        cells = [v["gap"], *(v["pipelines"][p]["crash_rate"] for p in (a, b))]
        ci = [f"{_points(c['difference'])} [{_points(c['ci95'][0])}, {_points(c['ci95'][1])}]" for c in cells]
        rc = " / ".join(_points(v["pipelines"][p]["route_completion"]["difference"]) for p in (a, b))
        lines.append(f"| {setting.replace('_', ' ')} | {ci[0]} | {_p(v['gap']['p_value'])} | "
                     f"{_p(v['gap']['p_sign_flip_seeds'])} | {ci[1]} | {ci[2]} | {rc} |")  # fmt: skip
    lines += ["", f"Holm over the {len(versus['holm'])} pre-registered tests:", "",
              "| Setting | Reading | p | p (Holm) | Reading |", "|---|---|---|---|---|"]  # fmt: skip
    for t in versus["holm"]:
        what = f"{a} − {b}" if t["reading"] == "contrast" else "gap vs baseline"
        lines.append(f"| {t['setting'].replace('_', ' ')} | {what} | {_p(t['p_value'])} | {_p(t['p_holm'])} | "
                     f"{t['decision']} |")  # fmt: skip
    return lines


def contrasts(rows: Mapping[str, Mapping[int, Any]], scenes: Sequence[str],
              families: Mapping[str, Sequence[tuple[str, str]]] | None = None) -> dict[str, Any]:  # fmt: skip
    """{setting: {"A-B": {metric: `paired_contrast`, "decision"}}} over the seeds both pipelines have. Without
    `families`, the five-seed sweep's reading: `CONTRASTS`, Holm over all of them. With them (v2), Holm within each
    family, every entry naming its `family`, and each metric's `random_effects` (`crossed_random_effects`) beside
    the bootstrap."""
    from catbench.bench.stats import crossed_random_effects

    groups = families if families is not None else {"all": CONTRASTS}
    out: dict[str, dict[str, Any]] = {}
    tested: dict[str, list[tuple[str, str]]] = {f: [] for f in groups}
    for setting in ("log_replay", "safety_critical"):
        out[setting] = {}
        for family, pairs in groups.items():
            for a, b in pairs:
                seeds = sorted(set(rows.get(a, {})) & set(rows.get(b, {})))
                if not seeds:
                    continue
                entry: dict[str, Any] = {"a": a, "b": b, "seeds": seeds}
                for metric, column in CONTRAST_METRICS.items():
                    rng = np.random.default_rng(np.random.SeedSequence(ANALYSIS_SEED))
                    ma = scene_matrix({s: rows[a][s] for s in seeds}, setting, column, scenes)
                    mb = scene_matrix({s: rows[b][s] for s in seeds}, setting, column, scenes)
                    entry[metric] = paired_contrast(ma, mb, rng)
                    if families is not None:
                        entry[metric]["random_effects"] = crossed_random_effects(ma - mb)
                if families is not None:
                    entry["family"] = family
                out[setting][f"{a}-{b}"] = entry
                tested[family].append((setting, f"{a}-{b}"))
    for keys in tested.values():
        adjusted = holm([out[s][k]["crash_rate"]["p_value"] for s, k in keys]) if keys else []
        for (setting, key), p in zip(keys, adjusted, strict=True):
            out[setting][key]["crash_rate"]["p_holm"] = p
            out[setting][key]["decision"] = "difference" if p < ALPHA else "not resolved"
    return out


def _points(x: float) -> str:
    return "—" if x is None or not math.isfinite(x) else f"{100 * x:+.1f}"


def _p(x: float) -> str:
    return "—" if x is None or not math.isfinite(x) else ("< 0.001" if x < 0.001 else f"{x:.3f}")


def contrasts_markdown(contrasts_: Mapping[str, Any]) -> list[str]:
    """The contrasts as markdown lines (crash rate, points; the README's pre-registered analysis); v2's families
    add a family column, Holm within each, and the crossed random-effects estimate beside the bootstrap."""
    entries = [(setting, e) for setting, by in contrasts_.items() for e in by.values()]
    v2 = any("family" in e for _, e in entries)
    if v2:
        order = {"primary": 0, "secondary": 1}
        entries.sort(key=lambda se: order.get(se[1]["family"], 2))
        sizes = {f: sum(e["family"] == f for _, e in entries) for f in order}
        holm_text = "Holm within each family (primary " + f"{sizes['primary']} tests, secondary {sizes['secondary']})"
    else:
        holm_text = f"Holm over the {len(entries)} tests"
    lines = [
        "Pre-registered contrasts (crash rate, A − B in points, paired by seed and scene; 95 % interval and p from a "
        f"two-way seed × scene bootstrap; {holm_text}; sign-flip tests over scenes and over seeds"
        + ("; RE: crossed random-effects estimate [95 % CI], shown, not used to decide):" if v2 else "):"),
        "",
        ("| Family " if v2 else "") + "| Setting | Contrast | Difference | 95 % CI | Relative | p | p (Holm) "
        "| p flip scenes | p flip seeds | Per seed | Route completion | "
        + ("RE [95 % CI] | " if v2 else "") + "Reading |",
        "|---" * (12 + 2 * v2) + "|",
    ]
    for setting, e in entries:
        c, rc = e["crash_rate"], e["route_completion"]
        rel = "—" if not math.isfinite(c["relative_change"]) else f"{100 * c['relative_change']:+.0f} %"
        re_cell = ""
        if v2:
            r = c["random_effects"]
            re_cell = f"{_points(r['difference'])} [{_points(r['ci95'][0])}, {_points(r['ci95'][1])}] | "
        per_seed = " / ".join(_points(x) for x in c["per_seed"]) if len(c["per_seed"]) <= 6 else (
            f"{sum(x < 0 for x in c['per_seed'])} of {len(c['per_seed'])} below 0")  # fmt: skip
        lines.append(
            (f"| {e['family']} " if v2 else "")
            + f"| {setting.replace('_', ' ')} | {e['a']} − {e['b']} | {_points(c['difference'])} | "
            f"[{_points(c['ci95'][0])}, {_points(c['ci95'][1])}] | {rel} | {_p(c['p_value'])} | "
            f"{_p(c['p_holm'])} | {_p(c['p_sign_flip_scenes'])} | {_p(c['p_sign_flip_seeds'])} | "
            f"{per_seed} | {_points(rc['difference'])} | {re_cell}{e['decision']} |"
        )
    if v2:
        lines += ["", *components_markdown(entries)]
    return lines


def components_markdown(entries: Sequence[tuple[str, Mapping[str, Any]]]) -> list[str]:
    """Per contrast, the crossed model's variance components of the paired (seed, scene) cell (points²)."""
    lines = ["Variance components of each paired crash-rate cell (crossed random effects, method of moments; SD in "
             "points):", "", "| Setting | Contrast | Seed SD | Scene SD | Residual SD | Seeds × scenes |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for setting, e in entries:
        r = e["crash_rate"]["random_effects"]
        sd = [f"{100 * math.sqrt(r['components'][k]):.1f}" if math.isfinite(r["components"][k]) else "—"
              for k in ("seed", "scene", "residual")]  # fmt: skip
        lines.append(f"| {setting.replace('_', ' ')} | {e['a']} − {e['b']} | {' | '.join(sd)} | "
                     f"{r['n_seeds']} × {r['n_scenes']} |")  # fmt: skip
    return lines


def attack_markdown(pipelines: Mapping[str, Any]) -> list[str]:
    """Per pipeline, the safety-critical attack accounting (mean ± sd over seeds, %)."""
    lines = [
        "Safety-critical attack accounting (CAT N = 1; mean ± sd over seeds of each run's last evaluations "
        "with rows, %):",
        "",
        "| Pipeline | Attack landed | Crash where it landed | Crash where CAT fell back | Attacked the logged path "
        "| Fall-back crashes: with the opponent | in the first second |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, p in pipelines.items():
        a = p["attack"]
        cells = [_spread(a[k]) for k in ATTACK_RATES] + [f"{a['n_attacked_logged']} episodes"]
        fallback = a["fallback_crashes"]
        cells += [_share(fallback[k], fallback["n"]) for k in ("with_opponent", "first_second")]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return lines


def _share(stat: Mapping[str, Any], n: int) -> str:
    """A pooled share with its Wilson interval and denominator ("31 % [26, 37] of 286")."""
    if not n:
        return "—"
    lo, hi = stat["ci95"]
    return f"{100 * stat['value']:.0f} % [{100 * lo:.0f}, {100 * hi:.0f}] of {n}"


def _spread(stat: Mapping[str, Any]) -> str:
    return "—" if not math.isfinite(stat["mean"]) else spread_text(stat["mean"], stat["std"], stat["n"])

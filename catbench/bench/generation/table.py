"""`table.md` of the generation benchmark, shaped like the CAT paper's Table 1, with the paper's figures beside ours.

Pure functions of `summary.json` (`catbench.bench.generation.summarize`) and the agents' registered labels, so a
table can be re-rendered from a summary without rerunning anything.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from catbench.agents.registry import agent_label

PAPER_TABLE1: dict[str, dict[str, Any]] = {
    "raw": {"replay": 0.00, "idm": 0.34, "pretrained": 0.14, "time_s": None},
    "m2i": {"replay": 0.47, "idm": 0.41, "pretrained": 0.19, "time_s": 0.41},
    "strive": {"replay": 0.85, "idm": 0.82, "pretrained": 0.66, "time_s": 153.10},
    "cat1": {"replay": 0.91, "idm": 0.71, "pretrained": 0.62, "time_s": 0.66},
    "cat5": {"replay": 0.91, "idm": 0.86, "pretrained": 0.69, "time_s": 3.34},
}
"""The paper's Table 1 (100 WOMD test scenes, MetaDrive): attack success per agent and time per scene (s).
The paper's CAT (N=5) time is five generation rounds (5 x its N=1 time), i.e. our `gen_time_per_scene_s`."""

WOMD_TEST_SCENES = 98
"""Test scenes of the CAT 500 WOMD set here (the paper used 100): a WOMD run on fewer is a small sample."""


def _pct(value: float | None, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "–"
    return f"{100 * value:.{digits}f} %"


def _ci(ci: Any) -> str:
    if not ci or ci[0] is None or ci[1] is None:
        return ""
    return f" [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]"


def _seconds(value: float | None) -> str:
    if value is None or not math.isfinite(value):
        return "–"
    return f"{value * 1000:.1f} ms" if value < 1.0 else f"{value:.2f} s"


def _time(stats: Mapping[str, Any] | None) -> str:
    if not stats or stats.get("mean") is None:
        return "–"
    return f"{_seconds(stats['mean'])} ± {_seconds(stats['std'])}"


def _paper(method: str, agents: list[str]) -> str:
    ref = PAPER_TABLE1.get(method)
    if ref is None:
        return "–"
    parts = [f"{100 * ref[a]:.0f}" if a in ref else "–" for a in agents]
    time = f", {ref['time_s']:.2f} s" if ref["time_s"] is not None else ""
    return " / ".join(parts) + " %" + time


def render_table(summary: Mapping[str, Any]) -> str:
    """Markdown: attack success with Wilson 95 % intervals and adversary-crash rates per agent, generation time
    per call and per scene (mean ± std), feasible and off-road rates (the logs as a row), vehicles removed."""
    methods: Mapping[str, Any] = summary["methods"]
    agents = list(next(iter(methods.values()))["agents"]) if methods else []
    prov = summary.get("provenance", {})
    bank = prov.get("bank", {})
    head = [
        f"# Generation benchmark (the CAT paper's Table 1): {bank.get('kind') or 'bank'} "
        f"{summary['bank_sha256'][:12]}, split {summary['split']}, {summary['n_scenes']} scenes, "
        f"seed {summary['seed']}",
        "",
        "Attack success: the ego crashes (any vehicle or VRU, at frame >= 11) in the generated scene, with the Wilson "
        "95 % interval; *adv.* counts crashes with the opponent itself. Time: one `generate` call (mean ± std; "
        f"workers = {prov.get('workers', '?')}), and per scene (all rounds of the method). Feasible / off-road: the "
        "judged plans (for CAT (N=5) the fifth round's) against the thresholds calibrated on the logs; off-road over "
        "the whole horizon (frames 11..90) and over the played frames (to the episode's crash or arrival; the Logs "
        "row's played figure is Raw's, whose plan is the log). The Logs row has no attack figures (the logs "
        "generate nothing; Raw data is their attack) and no time; *Removed*: other vehicles a judged plan takes out "
        "of the scene so that nothing blocks the opponent (mean per plan).",
        "",
    ]
    cols = ["Method"]
    for a in agents:
        cols += [agent_label(a), f"{agent_label(a)} adv."]
    cols += [
        "Time / call",
        "Time / scene",
        "Feasible",
        "Off-road",
        "Off-road (played)",
        "Removed",
        "Paper (" + "/".join(agent_label(a)[0] for a in agents) + ", time)",
    ]
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    logs = summary.get("logs", {})
    raw_played = methods.get("raw", {}).get("offroad_played_rate")
    log_plaus = [_pct(logs.get("feasible_rate")), _pct(logs.get("offroad_rate")), _pct(raw_played)]
    log_row = ["Logs"] + ["", ""] * len(agents) + ["", "", *log_plaus, "", ""]
    lines.append("| " + " | ".join(log_row) + " |")
    for method, m in methods.items():
        row = [m.get("label") or method]
        for a in agents:
            s = m["agents"][a]
            row += [_pct(s["attack_success_rate"]) + _ci(s["attack_success_ci95"]), _pct(s["adversary_crash_rate"])]
        removed = m.get("vehicles_removed_mean")
        row += [
            _time(m.get("gen_time_s")),
            _time(m.get("gen_time_per_scene_s")),
            _pct(m.get("feasible_rate")),
            _pct(m.get("offroad_rate")),
            _pct(m.get("offroad_played_rate")),
            "–" if removed is None else f"{removed:.2f}",
            _paper(method, agents),
        ]
        lines.append("| " + " | ".join(row) + " |")
    ns = sorted({m["agents"][a]["n"] for m in methods.values() for a in agents})
    foot = ["", f"Episodes judged per cell: {', '.join(map(str, ns))}."]
    skipped = [s for m in methods.values() for s in m.get("skipped", [])]
    if skipped:
        more = " ..." if len(skipped) > 10 else ""
        foot.append(f"Skipped units ({len(skipped)}): " + "; ".join(skipped[:10]) + more)
    for key, what in (("gen_time_s", "Median wall time per call"), ("gen_cpu_s", "Median CPU time per call")):
        medians = {k: (m.get(key) or {}).get("median") for k, m in methods.items()}
        medians = {k: v for k, v in medians.items() if v is not None}
        if medians:
            foot.append(f"{what}: " + ", ".join(f"{k} {_seconds(v)}" for k, v in medians.items()) + ".")
    foot.append(
        "Paper: 100 WOMD test scenes in MetaDrive (Table 1); its times are per scene on the authors' machine, "
        "its CAT (N=5) time covering five rounds."
    )
    note = small_sample_note(summary)
    if note:
        foot.append(note)
    return "\n".join(head + lines + foot + realism_table(summary)) + "\n"


def small_sample_note(summary: Mapping[str, Any]) -> str | None:
    """A note under the paper's figures for a WOMD test run on fewer than its 98 scenes: intervals that wide do
    not compare with the paper's 100 scenes."""
    kind = summary.get("provenance", {}).get("bank", {}).get("kind") or ""
    n = summary["n_scenes"]
    if not kind.startswith("womd") or summary["split"] != "test" or n >= WOMD_TEST_SCENES:
        return None
    return (f"Small sample: {n} of the {WOMD_TEST_SCENES} WOMD test scenes; see the intervals before comparing with "
            "the paper's figures (a run without --limit covers them all).")  # fmt: skip


def _num(value: float | None, digits: int = 2) -> str:
    return "–" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _realism_reading(summary: Mapping[str, Any], agents: list[str]) -> str:
    """How to read the realism figures, and how many plans they rest on."""
    ceiling = _num(summary.get("logs", {}).get("realism_ceiling"), 3)
    text = ("Better: a higher realistic share (the logs' own is the yardstick), a higher realism score (its ceiling, "
            f"the train logs scored against themselves, is {ceiling}; the Logs row is the logs scored the same way), "
            "lower W1 distances (closer to the logs) and lower crash, wrong-way and red-light rates.")  # fmt: skip
    n = summary.get("n_scenes")
    if n is None:
        return text
    n_logs = summary.get("logs", {}).get("n", n)
    return (f"{text} Each method's row rests on {n * len(agents)} judged plans ({n} scenes x {len(agents)} agents), "
            f"the Logs row on {n_logs} logged opponents: on few scenes the figures are noisy, and the logs can score "
            "below a generator.")  # fmt: skip


def _share_cell(share: Mapping[str, Any] | None) -> str:
    """"95.9 % [92, 98]" of a `realistic_share` figure; "–" without one."""
    if not share or share.get("share") is None:
        return "–"
    lo, hi = share["ci95"]
    return f"{_pct(share['share'])} [{100 * lo:.0f}, {100 * hi:.0f}]"


def realism_table(summary: Mapping[str, Any]) -> list[str]:
    """Lines of Table 1's "Realism" column group (docs/benchmarks.md, "Realism and fault"); none for a summary
    without realism figures."""
    methods = {k: m for k, m in summary["methods"].items() if m.get("realism")}
    if not methods:
        return []
    agents = list(next(iter(methods.values()))["agents"])
    cols = ["Method", "Realistic plans", "Realism score", "W1 speed (m/s)", "W1 accel. (m/s²)", "W1 yaw rate (rad/s)",
            "Adv.–other crashes", "Wrong-way", "Red light"]  # fmt: skip
    cols += [f"{agent_label(a)} at-fault / avoidable" for a in agents]
    lines = ["", "## Realism", "",
             "Against the train split's logged opponents (a pedestrian's or cyclist's plan: its type's logged "
             "tracks; a method with several types: plan-weighted means), over the judged plans' horizon: the share "
             "of realistic "
             "plans with its Wilson 95 % interval (each plan judged alone: a physical gate on its raw positions and "
             "its kinematics' likelihood among held-out train logs, docs/benchmarks.md), the WOSAC-style score (the "
             "logs scored under the plans' histograms, 2025 weights, the ego collision left out), Wasserstein-1 "
             "distances, the adversary's crashes with other traffic, wrong-way and red-light rates (– without "
             "signal states); per agent, of the attacks that hit the opponent, the share with the ego at fault (not "
             "hit from behind) and the share that braking at 6 m/s² avoids.", "", _realism_reading(summary, agents), "",
             "| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]  # fmt: skip
    logs = summary.get("logs", {})
    vru_logs = [(f"Logs (test {k})", v["realism"], v.get("realistic_share")) for k, v in logs.get("vru", {}).items()]
    for label, r, share in ([("Logs (test)", logs["realism"], logs.get("realistic_share"))] if logs.get("realism")
                            else []) + vru_logs + [
        (m.get("label") or k, m["realism"]["horizon"], m.get("realistic_share")) for k, m in methods.items()
    ]:  # fmt: skip
        w1, rates = r["w1"], r["rates"]
        row = [label, _share_cell(share), _num(r["score"], 3), _num(w1["speed"]), _num(w1["accel"]),
               _num(w1["yaw_rate"], 3), _pct(rates["collision_other"]), _pct(rates["wrong_way"]),
               _pct(rates["red_light"])]  # fmt: skip
        if label.startswith("Logs"):
            row += [""] * len(agents)
        else:
            m = next(v for k, v in methods.items() if (v.get("label") or k) == label)
            fa = m["realism"]["agents"]
            row += [f"{_pct(fa[a]['ego_at_fault_share'], 0)} / {_pct(fa[a]['avoidable_share'], 0)}" for a in agents]
        lines.append("| " + " | ".join(row) + " |")
    return lines

"""`leaderboard render`: the board (`leaderboard/README.md`, `leaderboard/index.html`) from the submission files.

Every file under `ROOT/submissions/<track>/` must pass `leaderboard validate` first; one that does not stops the
render (a board never shows an unchecked figure). The tables are built as DataFrames, one per track and bank,
sorted by the track's key metric — generator: attack success against IDM, highest first; policy: crash rate on
the safety-critical scenes, lowest first; ties by name — ranked so that entries whose 95 % intervals overlap tie
(`tied_ranks`), and written as Markdown and as one static HTML page (inline
CSS, no scripts, no external assets). Nothing in the output depends on the time or the machine, so a rerun on the
same files is byte-identical, which a test checks against the committed board.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from pathlib import Path

import pandas as pd
from pydantic import ValidationError

from catbench.bench.stats import spread_text
from catbench.io import write_atomic
from catbench.leaderboard.checks import check_file, schema_problems
from catbench.leaderboard.schema import CrossMatrix, GeneratorSubmission, PolicySubmission, dump
from catbench.scenario.bank import Bank
from catbench.scenario.types import ScenarioError

Submission = GeneratorSubmission | PolicySubmission
CROSS_FILE = "cross.json"
VERIFIED = "✓ verified"
AGENT_COLUMNS = (("replay", "vs Replay"), ("idm", "vs IDM"), ("pretrained", "vs Pretrained"))


def default_root() -> Path:
    """The checkout's top-level `leaderboard/` folder."""
    return Path(__file__).resolve().parents[2] / "leaderboard"


def write_submission(sub: Submission, folder: Path) -> Path:
    path = Path(folder) / f"{sub.method.name}.json"
    write_atomic(path, dump(sub).encode())
    return path


def load_submissions(root: Path, banks: Sequence[Bank]) -> list[Submission]:
    """Every submission under `root/submissions`, in path order; any invalid file raises, listing its problems."""
    subs, errors = [], []
    for path in sorted((root / "submissions").glob("*/*.json")):
        sub, problems = check_file(path, banks)
        errors += [f"{path}: {p}" for p in problems]
        if sub is not None:
            subs.append(sub)
    if errors:
        raise ScenarioError("refusing to render invalid submissions:\n" + "\n".join(errors))
    return subs


def load_cross(root: Path) -> CrossMatrix | None:
    path = root / CROSS_FILE
    if not path.exists():
        return None
    try:
        return CrossMatrix.model_validate_json(path.read_text())
    except ValidationError as err:
        raise ScenarioError(f"{path}: " + "; ".join(str(p) for p in schema_problems(err))) from None


def _pct(rate: float, ci: Sequence[float] | None = None) -> str:
    text = f"{100 * rate:.1f} %"
    return text + (f" [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]" if ci is not None else "")


def _seconds(value: float) -> str:
    return f"{1000 * value:.1f} ms" if value < 1.0 else f"{value:.2f} s"


def _bank_label(sha: str, banks: Sequence[Bank]) -> str:
    source = next((b.source for b in banks if b.sha256 == sha), "")
    kind = "synthetic" if source.startswith("synthetic") else ("WOMD" if "waymo" in source or "womd" in source else "")
    return f"{kind} bank {sha[:12]}".strip()


def generator_frame(subs: Sequence[GeneratorSubmission]) -> pd.DataFrame:
    """One row per generator submission: display columns plus the sort key `_key` (attack success vs IDM)."""
    rows = []
    for s in subs:
        m = s.metrics
        row = {"Generator": s.method.name, "Description": s.method.description,
               "Status": VERIFIED if s.status == "verified" else "self-reported"}  # fmt: skip
        for agent, label in AGENT_COLUMNS:
            a = m.agents.get(agent)
            row[label] = _pct(a.attack_success_rate, a.attack_success_ci95) if a else "–"
        idm = m.agents.get("idm")
        row["Adv. crash vs IDM"] = _pct(idm.adversary_crash_rate, idm.adversary_crash_ci95) if idm else "–"
        row.update({"Feasible": _pct(m.feasible_rate), "Off-road": _pct(m.offroad_rate),
                    "Time / call": _seconds(m.gen_time_per_call_s), "Scenes": str(s.benchmark.n_scenarios),
                    "_key": -(idm.attack_success_rate if idm else -1.0), "_bank": s.benchmark.bank_sha256,
                    "_lo": -idm.attack_success_ci95[1] if idm else 1.0,
                    "_hi": -idm.attack_success_ci95[0] if idm else 1.0})  # fmt: skip
        rows.append(row)
    return _ranked(pd.DataFrame(rows), "Generator")


def policy_frame(subs: Sequence[PolicySubmission]) -> pd.DataFrame:
    """One row per policy submission, sorted by crash rate on the safety-critical scenes (`_key`)."""
    rows = []
    for s in subs:
        sc, lr = s.metrics.safety_critical, s.metrics.log_replay

        def spread(stat) -> str:
            return f"{spread_text(stat.mean, stat.std, len(stat.per_seed))} %"

        rows.append({
            "Policy": s.method.name, "Description": s.method.description,
            "Status": VERIFIED if s.status == "verified" else "self-reported",
            "Crash (safety-critical)": _pct(sc.crash_rate.mean, sc.crash_rate.ci95),
            "Route completion (safety-critical)": spread(sc.route_completion),
            "Crash (log replay)": _pct(lr.crash_rate.mean, lr.crash_rate.ci95),
            "Route completion (log replay)": spread(lr.route_completion),
            "Out of road (log replay)": _pct(lr.out_of_road_rate.mean, lr.out_of_road_rate.ci95),
            "Success (log replay)": _pct(lr.success_rate.mean, lr.success_rate.ci95),
            "Speed ratio (log replay)": f"{lr.mean_speed_ratio.mean:.2f}",
            "Seeds": str(len(s.seeds)), "Scenes": str(s.benchmark.n_scenarios),
            "_key": sc.crash_rate.mean, "_bank": s.benchmark.bank_sha256,
            "_lo": sc.crash_rate.ci95[0], "_hi": sc.crash_rate.ci95[1],
        })  # fmt: skip
    return _ranked(pd.DataFrame(rows), "Policy")


def tied_ranks(lo: Sequence[float], hi: Sequence[float]) -> list[str]:
    """Ranks that tie inside noise: an entry's rank is 1 + the number of entries whose whole 95 % interval of the
    key (lower is better) lies below its own; entries sharing a rank are shown as ties ("2="). Overlapping intervals
    thus never order two entries, although the relation is not transitive (A may outrank C while both tie with B)."""
    ranks = [1 + sum(h < low for h in hi) for low in lo]
    return [f"{r}=" if ranks.count(r) > 1 else str(r) for r in ranks]


def _ranked(frame: pd.DataFrame, name: str) -> pd.DataFrame:
    """Sorted by bank, key and name, with a "#" column of `tied_ranks` per bank."""
    if frame.empty:
        return frame
    frame = frame.sort_values(["_bank", "_key", name], kind="stable").reset_index(drop=True)
    ranks = pd.Series("", index=frame.index)
    for _, group in frame.groupby("_bank"):
        ranks[group.index] = tied_ranks(list(group["_lo"]), list(group["_hi"]))
    frame.insert(0, "#", ranks)
    return frame.drop(columns=["_lo", "_hi"])


def cross_frame(cross: CrossMatrix | None) -> pd.DataFrame:
    """Generators (rows) by policies (columns): attack success with its Wilson interval."""
    if cross is None or not cross.cells:
        return pd.DataFrame()
    cells = pd.DataFrame(
        [
            {"Generator": c.generator, "policy": c.policy, "value": _pct(c.attack_success_rate, c.attack_success_ci95)}
            for c in cross.cells
        ]
    )
    table = cells.pivot(index="Generator", columns="policy", values="value").fillna("–")
    return table.sort_index().reindex(sorted(table.columns), axis=1).reset_index().rename_axis(columns=None)


def _visible(frame: pd.DataFrame) -> pd.DataFrame:
    return frame[[c for c in frame.columns if not c.startswith("_")]]


def _markdown(frame: pd.DataFrame) -> str:
    frame = _visible(frame)
    lines = ["| " + " | ".join(frame.columns) + " |", "|" + "---|" * len(frame.columns)]
    lines += [
        "| " + " | ".join(str(v).replace("|", "\\|") for v in row) + " |" for row in frame.itertuples(index=False)
    ]
    return "\n".join(lines) + "\n"


CELL_CLASSES = {"Generator": ' class="name"', "Policy": ' class="name"', "Description": ' class="desc"'}
"""Columns that read as text (left-aligned; the description wraps) rather than as figures."""


def _html_cell(text: str) -> str:
    """A figure's interval ("93.9 % [87, 97]") goes on a second, smaller line: the tables then fit a page's width."""
    value, sep, interval = text.partition(" [")
    if not sep or not interval.endswith("]"):
        return html.escape(text)
    return f'{html.escape(value)}<br><span class="ci">[{html.escape(interval)}</span>'


def _html_table(frame: pd.DataFrame) -> str:
    frame = _visible(frame)
    head = "".join(f"<th>{html.escape(c)}</th>" for c in frame.columns)
    kinds = [CELL_CLASSES.get(c, "") for c in frame.columns]
    body = "\n".join(
        "<tr>" + "".join(f"<td{k}>{_html_cell(str(v))}</td>" for k, v in zip(kinds, row, strict=True)) + "</tr>"
        for row in frame.itertuples(index=False)
    )
    return f'<div class="scroll"><table>\n<thead><tr>{head}</tr></thead>\n<tbody>\n{body}\n</tbody>\n</table></div>\n'


INTRO = (
    "Generated by `python -m catbench leaderboard render` from `submissions/` (do not edit by hand). Submissions follow"
    " `schema.json`; `leaderboard validate` recomputes every figure from the submission's episodes, and entries marked "
    f"{VERIFIED} were re-run episode by episode with `leaderboard verify --write`. Rates in per cent with Wilson 95 % "
    "intervals in brackets."
)
SECTIONS = (
    ("Generator track", "attack success against the reference agents on the test split, sorted by attack success "
                        "against IDM (highest first); time: wall time of one generate call on the submitter's "
                        "machine."),
    ("Policy track", "driving on the test split with logged traffic and on CAT (N = 1) scenes generated against the "
                     "policy's own rollout, sorted by crash rate on the safety-critical scenes (lowest first); route "
                     "completion as mean ± std over seeds."),
    ("Cross-evaluation", "every generator submission (rows) against every policy submission's agent (columns): attack "
                         "success (`leaderboard cross`)."),
)  # fmt: skip


def _sections(subs: Sequence[Submission], cross: CrossMatrix | None, banks: Sequence[Bank]):
    """(title, text, [(bank label, frame)]) per section of the board."""
    gens = generator_frame([s for s in subs if isinstance(s, GeneratorSubmission)])
    pols = policy_frame([s for s in subs if isinstance(s, PolicySubmission)])
    out = []
    for (title, text), frame in zip(SECTIONS[:2], (gens, pols), strict=True):
        groups = [] if frame.empty else [(_bank_label(b, banks), g) for b, g in frame.groupby("_bank", sort=True)]
        out.append((title, text, groups))
    cells = cross_frame(cross)
    if cross is not None and not cells.empty:
        label = f"{_bank_label(cross.bank_sha256, banks)}, seed {cross.seed}, " + (
            f"first {cross.limit} scenes" if cross.limit else "all scenes"
        )
        out.append((*SECTIONS[2], [(label, cells)]))
    else:
        out.append((*SECTIONS[2], []))
    return out


def render_markdown(sections) -> str:
    parts = ["# catbench leaderboard\n", INTRO + "\n"]
    for title, text, groups in sections:
        parts.append(f"## {title}\n")
        parts.append(text[0].upper() + text[1:] + "\n")
        if not groups:
            parts.append("No submissions yet.\n")
        for label, frame in groups:
            parts.append(f"{label}:\n\n" + _markdown(frame))
    return "\n".join(parts)


STYLE = """body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em;color:#1b1f24;}
h1{font-size:1.6em;}h2{margin-top:1.6em;border-bottom:1px solid #d0d7de;padding-bottom:.2em;}
table{border-collapse:collapse;margin:.6em 0 1.2em;font-size:.9em;}
div.scroll{overflow-x:auto;max-width:100%;}
th,td{border:1px solid #d0d7de;padding:.3em .6em;text-align:right;white-space:nowrap;}
th{background:#f6f8fa;white-space:normal;vertical-align:bottom;min-width:4.5em;max-width:9em;}
td.name,td.desc{text-align:left;}td.desc{white-space:normal;min-width:8em;max-width:16em;}
span.ci{font-size:.85em;color:#57606a;}
tbody tr:nth-child(even){background:#fafbfc;}p.bank{font-weight:600;margin-bottom:0;}"""


def render_html(sections) -> str:
    intro = html.escape(INTRO).replace("`", "")
    parts = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
             "<title>catbench leaderboard</title>", f"<style>\n{STYLE}\n</style>", "</head>", "<body>",
             "<h1>catbench leaderboard</h1>", f"<p>{intro}</p>"]  # fmt: skip
    for title, text, groups in sections:
        parts.append(f"<h2>{html.escape(title)}</h2>")
        parts.append(f"<p>{html.escape(text[0].upper() + text[1:]).replace('`', '')}</p>")
        if not groups:
            parts.append("<p>No submissions yet.</p>")
        for label, frame in groups:
            parts.append(f'<p class="bank">{html.escape(label)}</p>')
            parts.append(_html_table(frame))
    parts += ["</body>", "</html>", ""]
    return "\n".join(parts)


def render_board(root: Path, banks: Sequence[Bank], check: bool = False) -> list[Path]:
    """Write (or with `check`, only compare) `root/README.md` and `root/index.html`; returns the files that
    changed (were out of date)."""
    sections = _sections(load_submissions(root, banks), load_cross(root), banks)
    outputs = {root / "README.md": render_markdown(sections), root / "index.html": render_html(sections)}
    changed = []
    for path, text in outputs.items():
        if not path.exists() or path.read_text() != text:
            changed.append(path)
            if not check:
                write_atomic(path, text.encode())
    return changed

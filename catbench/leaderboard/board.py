"""`leaderboard render`: the board (`leaderboard/README.md`, `leaderboard/index.html`) from the submission files.

Every file under `ROOT/submissions/<track>/` must pass `leaderboard validate` first; one that does not stops the
render (a board never shows an unchecked figure). The tables are built as DataFrames, one per track and bank,
sorted by the track's key metric — generator: attack success against IDM, highest first; policy: crash rate on
the safety-critical scenes, lowest first; ties by name — ranked so that entries whose 95 % intervals overlap tie
(`tied_ranks`), and written as Markdown and as one static HTML page (inline CSS and a few lines of inline script
that sort a table by a clicked column; no external assets). Names link to the entry files, WOMD entries show the
paper's figure for the same method, and an entry on a bank not named is checked without its scene coverage, so
the board can be rebuilt without the WOMD scenes. Nothing in the output depends on the time or the machine, so a
rerun on the same files is byte-identical, which a test checks against the committed board.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

import pandas as pd
from pydantic import ValidationError

from catbench.bench.stats import spread_text
from catbench.errors import CatbenchError
from catbench.io import write_atomic
from catbench.leaderboard.checks import capped, check_submission, parse, schema_problems
from catbench.leaderboard.page import render_page
from catbench.leaderboard.schema import CrossMatrix, GeneratorMetrics, GeneratorSubmission, PolicySubmission, dump
from catbench.scenario.bank import Bank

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
    """Every submission under `root/submissions`, in path order; any invalid file raises, listing its problems. An
    entry on a bank not named is checked in full except its scene coverage (which needs the bank), so that the
    board can be rebuilt without the WOMD scenes; `render` says so."""
    subs, errors, unchecked = [], [], []
    known = {b.sha256 for b in banks}
    for path in sorted((root / "submissions").glob("*/*.json")):
        sub, problems = parse(path)
        if sub is not None:
            on_named = sub.benchmark.bank_sha256 in known
            problems = check_submission(sub, banks if on_named else None, path)
            unchecked += [] if on_named else [path.name]
            subs.append(sub)
        errors += [f"{path}: {line}" for line in capped(problems)]
    if len(errors) == 1:
        raise CatbenchError(f"refusing an invalid submission: {errors[0]}")
    if errors:
        raise CatbenchError(f"refusing invalid submissions ({len(errors)} problems):\n" + "\n".join(errors))
    if unchecked:
        print(f"note: {len(unchecked)} entries on banks not named (pass --bank), scene coverage not checked: "
              f"{', '.join(unchecked)}", file=sys.stderr)  # fmt: skip
    return subs


def load_cross(root: Path) -> CrossMatrix | None:
    path = root / CROSS_FILE
    if not path.exists():
        return None
    try:
        return CrossMatrix.model_validate_json(path.read_text())
    except ValidationError as err:
        raise CatbenchError(f"{path}: " + "; ".join(str(p) for p in schema_problems(err))) from None


def _pct(rate: float, ci: Sequence[float] | None = None) -> str:
    text = f"{100 * rate:.1f} %"
    return text + (f" [{100 * ci[0]:.0f}, {100 * ci[1]:.0f}]" if ci is not None else "")


def _seconds(value: float) -> str:
    return f"{1000 * value:.1f} ms" if value < 1.0 else f"{value:.2f} s"


WOMD_BANK_SHA256 = "5e742f97d7099b6c66b68a90f69ee478331037a4c33e42cbb6a41676b2cdb003"
"""The CAT paper's 500 WOMD scenes as `scenarios import` builds them: its entries get the paper's figures beside
them, and the board names the bank without it being at hand."""


def _bank_label(sha: str, banks: Sequence[Bank]) -> str:
    source = next((b.source for b in banks if b.sha256 == sha), "")
    kind = "WOMD" if sha == WOMD_BANK_SHA256 else ("synthetic" if source.startswith("synthetic") else "")
    return f"{kind} bank {sha[:12]}".strip()


def _status(s: Submission, statuses: Mapping[str, str]) -> str:
    """The project's status of the entry (`catbench.leaderboard.reverify.shown_status`: its last full re-run, for
    this very file), never what the file claims: "✓ verified" only where every seed re-ran and agreed."""
    status = statuses.get(s.method.name, "self-reported")
    return VERIFIED if status == "verified" else status


def entry_statuses(root: Path, subs: Sequence[Submission]) -> dict[str, str]:
    """{entry name: the status the board shows} from `root/status.json` (`leaderboard reverify --write`)."""
    from catbench.leaderboard.reverify import shown_status

    return {s.method.name: shown_status(root, s.method.name, root / "submissions" / s.track / f"{s.method.name}.json")
            for s in subs}  # fmt: skip


def _name(s: Submission) -> str:
    """The entry's name as a link to its JSON file (Markdown; the HTML writer turns it into an anchor)."""
    return f"[{s.method.name}](submissions/{s.track}/{s.method.name}.json)"


def _about(s: Submission) -> str:
    """Description and authors: the submitter's words, plain text (the writers escape it and link nothing in it;
    the method's url goes beside it, from `_url`)."""
    return s.method.description + (f" — {', '.join(s.method.authors)}" if s.method.authors else "")


def generator_frame(subs: Sequence[GeneratorSubmission], statuses: Mapping[str, str]) -> pd.DataFrame:
    """One row per generator submission: display columns plus the sort key `_key` (attack success vs IDM)."""
    rows = []
    for s in subs:
        m = s.metrics
        row = {"Generator": _name(s), "Description": _about(s), "Status": _status(s, statuses),
               "_url": s.method.url or ""}  # fmt: skip
        for agent, label in AGENT_COLUMNS:
            a = m.agents.get(agent)
            row[label] = _pct(a.attack_success_rate, a.attack_success_ci95) if a else "–"
        row["Paper (Replay / IDM / Pretrained)"] = _paper_table1(s)
        idm = m.agents.get("idm")
        row["Adv. crash vs IDM"] = _pct(idm.adversary_crash_rate, idm.adversary_crash_ci95) if idm else "–"
        real = m.realistic_share
        row.update({"Feasible": _pct(m.feasible_rate), "Off-road": _pct(m.offroad_rate),
                    "Realistic plans": _pct(real.share, real.ci95) if real else "–", **_realism_cells(m),
                    **_vru_cells(m),
                    "Time / call": _seconds(m.gen_time_per_call_s),
                    "_scenes": f"{s.benchmark.n_scenarios} {s.benchmark.split} scenes",
                    "_key": -(idm.attack_success_rate if idm else -1.0), "_bank": s.benchmark.bank_sha256,
                    "_lo": -idm.attack_success_ci95[1] if idm else 1.0,
                    "_hi": -idm.attack_success_ci95[0] if idm else 1.0})  # fmt: skip
        rows.append(row)
    return _ranked(pd.DataFrame(rows), "Generator")


REALISM_COLUMNS = ("Realism score", "W1 speed (m/s)", "W1 accel. (m/s²)", "W1 yaw rate (rad/s)",
                   "Adv.–other crash vs IDM", "Ego at fault vs IDM", "Avoidable vs IDM")  # fmt: skip
"""The generator track's realism column group: the pooled plans' score and W1 distances (as Table 1's "Realism"
table), then against IDM the adversary's crashes with other traffic and the fault shares of its hits."""


def _number(value: float | None, digits: int) -> str:
    return "–" if value is None else f"{value:.{digits}f}"


def _realism_cells(m: GeneratorMetrics) -> dict[str, str]:
    """The realism column group's cells; "–" throughout for an entry made before realism was measured, and for a
    share without a hit to take it over."""
    r = m.realism
    if r is None:
        return dict.fromkeys(REALISM_COLUMNS, "–")
    w1 = r.horizon.w1
    cells = [_number(r.horizon.score, 3), _number(w1.get("speed"), 2), _number(w1.get("accel"), 2),
             _number(w1.get("yaw_rate"), 3)]  # fmt: skip
    idm = r.agents.get("idm")
    if idm is None:
        return dict(zip(REALISM_COLUMNS, cells + ["–"] * 3, strict=True))
    cells.append(_pct(idm.adv_other_crash_rate, idm.adv_other_crash_ci95))
    for share, ci in ((idm.ego_at_fault_share, idm.ego_at_fault_ci95), (idm.avoidable_share, idm.avoidable_ci95)):
        cells.append("–" if share is None else _pct(share, ci))
    return dict(zip(REALISM_COLUMNS, cells, strict=True))


VRU_COLUMNS = ("VRU opponents", "VRU hit vs Replay / IDM / Pretrained")
"""The generator track's VRU column group (docs/vru.md): the judged plans whose opponent is a pedestrian or cyclist,
and per agent the share where the ego hit that VRU."""


def _vru_cells(m: GeneratorMetrics) -> dict[str, str]:
    """The VRU column group's cells; "–" for an entry without a pedestrian or cyclist opponent (or made before
    opponents carried their type)."""
    v = m.vru
    if v is None:
        return dict.fromkeys(VRU_COLUMNS, "–")
    types = ", ".join(f"{n} {t}" for t, n in sorted(v.opponents.items()))
    hits = " / ".join(f"{100 * v.agents[a].vru_hit_rate:.0f}" if a in v.agents else "–" for a, _ in AGENT_COLUMNS)
    return dict(zip(VRU_COLUMNS, [f"{sum(v.opponents.values())} of {v.n_plans} ({types})", f"{hits} %"], strict=True))


def _paper_table1(s: GeneratorSubmission) -> str:
    """The paper's Table-1 attack success of the same method, for an entry on the paper's WOMD scenes."""
    from catbench.bench.generation.table import PAPER_TABLE1

    ref = PAPER_TABLE1.get(str(s.method.parameters.get("method")))
    if ref is None or s.benchmark.bank_sha256 != WOMD_BANK_SHA256:
        return "–"
    return " / ".join(f"{100 * ref[a]:.0f}" for a, _ in AGENT_COLUMNS) + " %"


def _paper_table2(s: PolicySubmission) -> str:
    """The paper's Table-2 (route completion, crash rate) of the same training pipeline, for an entry on the
    paper's WOMD scenes ("table2-<pipeline>")."""
    from catbench.bench.table2.config import PAPER_TABLE2

    ref = PAPER_TABLE2.get(s.method.name.removeprefix("table2-"))
    if ref is None or s.benchmark.bank_sha256 != WOMD_BANK_SHA256:
        return "–"
    return f"SC crash {ref['safety_critical'][1]:.1f} %, RC {ref['safety_critical'][0]:.1f} %"


def _over_scenes(mean: float, n_scenes: int) -> tuple[float, float]:
    """A seed-averaged rate's Wilson interval over the scenes: the seeds replay the same scenes, so pooling them
    as more scenes (the stored `ci95`) would overstate what is known."""
    from catbench.bench.stats import wilson_interval

    return wilson_interval(round(mean * n_scenes), n_scenes)


def policy_frame(subs: Sequence[PolicySubmission], statuses: Mapping[str, str]) -> pd.DataFrame:
    """One row per policy submission, sorted by crash rate on the safety-critical scenes (`_key`)."""
    rows = []
    for s in subs:
        sc, lr = s.metrics.safety_critical, s.metrics.log_replay

        def spread(stat) -> str:  # no "± 0.0" where every seed gave the same figure (the same episodes)
            n_seeds = len(set(stat.per_seed.values()))
            return f"{spread_text(stat.mean, stat.std, n_seeds)} %"

        n = s.benchmark.n_scenarios
        crash_sc = _over_scenes(sc.crash_rate.mean, n)
        rows.append({
            "Policy": _name(s), "Description": _about(s), "Status": _status(s, statuses), "_url": s.method.url or "",
            "Crash (safety-critical)": _pct(sc.crash_rate.mean, crash_sc),
            "Route completion (safety-critical)": spread(sc.route_completion),
            "Crash (log replay)": _pct(lr.crash_rate.mean, _over_scenes(lr.crash_rate.mean, n)),
            "Route completion (log replay)": spread(lr.route_completion),
            "Out of road (log replay)": _pct(lr.out_of_road_rate.mean, _over_scenes(lr.out_of_road_rate.mean, n)),
            "Success (log replay)": _pct(lr.success_rate.mean, _over_scenes(lr.success_rate.mean, n)),
            "Speed ratio (log replay)": f"{lr.mean_speed_ratio.mean:.2f}",
            "Seeds × scenes": f"{len(s.seeds)} × {n}", "Paper": _paper_table2(s),
            "_key": sc.crash_rate.mean, "_bank": s.benchmark.bank_sha256,
            "_lo": crash_sc[0], "_hi": crash_sc[1],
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
    def value(c) -> str:  # a count when there are too few scenes for a rate to mean anything
        if c.n < CROSS_MIN_N:
            return f"{round(c.attack_success_rate * c.n)} of {c.n}"
        return _pct(c.attack_success_rate, c.attack_success_ci95)

    cells = pd.DataFrame([{"Generator": c.generator, "policy": c.policy, "value": value(c)} for c in cross.cells])
    table = cells.pivot(index="Generator", columns="policy", values="value").fillna("–")
    return table.sort_index().reindex(sorted(table.columns), axis=1).reset_index().rename_axis(columns=None)


CROSS_MIN_N = 20
"""Below this many episodes a cross cell shows its count, not a rate."""


def _visible(frame: pd.DataFrame) -> pd.DataFrame:
    return frame[[c for c in frame.columns if not c.startswith("_")]]


def _md_cell(text: str) -> str:
    """A table cell's text kept on its row and free of markup: no line break, pipe or HTML (the schema already
    refuses control characters and angle brackets; this holds for anything that reaches the writer)."""
    return " ".join(text.split()).replace("|", "\\|").replace("<", "&lt;").replace(">", "&gt;")


MARKDOWN_SPECIALS = re.compile(r"([\\`*_\[\]()#~!&])")
"""What Markdown would read as markup in the submitter's words (a pipe is `_md_cell`'s), backslash-escaped."""


def _md_text(text: str) -> str:
    """The submitter's words as Markdown that renders as the same plain text: no emphasis, no link, no HTML."""
    return _md_cell(MARKDOWN_SPECIALS.sub(r"\\\1", text))


def _markdown(frame: pd.DataFrame) -> str:
    """A board table; the submitter's words escaped, the entry's url (validated, `Url`) linked beside them."""
    urls = list(frame["_url"]) if "_url" in frame else [""] * len(frame)
    frame = _visible(frame)
    lines = ["| " + " | ".join(frame.columns) + " |", "|" + "---|" * len(frame.columns)]
    for url, (_, row) in zip(urls, frame.iterrows(), strict=True):
        cells = []
        for column, value in row.items():
            if column == "Description":
                cells.append(_md_text(str(value)) + (f" [link](<{url}>)" if url else ""))
            else:
                cells.append(_md_cell(str(value)))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


LEAD = ("Rates in per cent with Wilson 95 % intervals in brackets; each name links to its entry's JSON file; "
        "click a column header to sort.")  # fmt: skip
INTRO = (
    "Generated by `python -m catbench leaderboard render` from `submissions/` (do not edit by hand). Submissions follow"
    " `schema.json`; `leaderboard validate` recomputes every figure from the submission's episodes, and entries marked "
    f"{VERIFIED} were re-run episode by episode with `leaderboard verify --write` (the record says what was re-run; "
    "validate refuses one that no longer matches the entry). Descriptions and authors are the submitters' words, "
    "shown as plain text."
)
SECTIONS = (
    ("Generator track", "attack success against the reference agents on the test split, sorted by attack success "
                        "against IDM (highest first); realism: the WOSAC-style score and Wasserstein-1 distances of "
                        "the adversary's speed, acceleration and yaw rate to the train split's logged opponents, all "
                        "agents' plans pooled (validate checks them for consistency, verify recomputes them), then "
                        "against IDM the adversary's crashes with other traffic and, of its attacks that hit the "
                        "opponent, the share with the ego at fault (not hit from behind) and the share braking at "
                        "6 m/s² avoids (– for entries made before realism was measured, or without such a hit); "
                        "VRU: the judged plans whose opponent is a pedestrian or cyclist (realism then against the "
                        "train split's logged VRUs of its type) and per agent the share where the ego hit it (– "
                        "for entries without one); "
                        "time: wall time of one generate call on the submitter's machine (verify checks it within "
                        "10× of its re-run's); paper: the CAT paper's Table 1 (100 WOMD scenes, MetaDrive) for the "
                        "same method."),
    ("Policy track", "driving on the test split with logged traffic and on CAT (N = 1) scenes generated against the "
                     "policy's own rollout, sorted by crash rate on the safety-critical scenes (lowest first); route "
                     "completion as mean ± std over seeds (the mean alone where every seed gave the same figure); "
                     "rate intervals over the scenes (the seeds replay the same scenes); paper: the CAT paper's "
                     "Table 2 (safety-critical crash rate and route completion). "
                     "The Table-2 runs: [training curves](results/table2/curves.png), "
                     "[table with contrasts](results/table2/table.md)."),
    ("Cross-evaluation", "every generator submission (rows) against every policy submission's agent (columns): attack "
                         f"success (`leaderboard cross`); below {CROSS_MIN_N} episodes a cell is a count, not a "
                         "rate."),
)  # fmt: skip


def _group_label(sha: str, frame: pd.DataFrame, banks: Sequence[Bank]) -> str:
    """A table's bank, and the scenes its generator entries ran on (a column less: the board takes whole splits)."""
    scenes = sorted(set(frame["_scenes"])) if "_scenes" in frame else []
    return ", ".join([_bank_label(sha, banks), *scenes])


def _sections(subs: Sequence[Submission], cross: CrossMatrix | None, banks: Sequence[Bank],
              statuses: Mapping[str, str]):  # fmt: skip
    """(title, text, [(bank label, frame)]) per section of the board."""
    gens = generator_frame([s for s in subs if isinstance(s, GeneratorSubmission)], statuses)
    pols = policy_frame([s for s in subs if isinstance(s, PolicySubmission)], statuses)
    out = []
    for (title, text), frame in zip(SECTIONS[:2], (gens, pols), strict=True):
        groups = [] if frame.empty else [(_group_label(b, g, banks), g) for b, g in frame.groupby("_bank", sort=True)]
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
    parts = ["# catbench leaderboard\n", f"{INTRO} {LEAD}\n"]
    for title, text, groups in sections:
        parts.append(f"## {title}\n")
        parts.append(text[0].upper() + text[1:] + "\n")
        if not groups:
            parts.append("No submissions yet.\n")
        for label, frame in groups:
            parts.append(f"{label}:\n\n" + _markdown(frame))
    return "\n".join(parts)


def render_board(root: Path, banks: Sequence[Bank], check: bool = False) -> list[Path]:
    """Write (or with `check`, only compare) `root/README.md` and `root/index.html`; returns the files that
    changed (were out of date)."""
    subs = load_submissions(root, banks)
    sections = _sections(subs, load_cross(root), banks, entry_statuses(root, subs))
    outputs = {root / "README.md": render_markdown(sections), root / "index.html": render_page(LEAD, INTRO, sections)}
    changed = []
    for path, text in outputs.items():
        if not path.exists() or path.read_text() != text:
            changed.append(path)
            if not check:
                write_atomic(path, text.encode())
    return changed

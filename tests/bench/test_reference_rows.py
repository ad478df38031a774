"""Fixed per-episode rows of the generation benchmark, of `evaluate` and of the rendered episodes' traffic.

The references under tests/data/reference_rows/ were written before the attack rounds moved into
`catbench.bench.runner`; a refactor of the rounds, the seeds or the traffic types must reproduce them: every
count, flag, id and seed exactly, every float within float32 noise (`rel` 1e-4 / `abs` 1e-5; the policy and the prior
run float32 kernels that differ between x86-64 CPUs in the last bits). STRIVE-like rows are left out: its per-scene
Adam search of the latent amplifies those bits into other plans (3 of 24 synthetic episodes differ between an AMD
EPYC and an Intel Xeon). Regenerate them only for a deliberate change of results:

    python tests/bench/test_reference_rows.py
"""

from __future__ import annotations

import csv
import io
import json
import sys
from pathlib import Path

import pytest

DATA = Path(__file__).resolve().parents[1] / "data" / "reference_rows"
GENERATION = DATA / "generation_episodes.csv"
EVALUATION = DATA / "eval_episodes.csv"
RENDER = DATA / "render_traffic.json"
AGENTS = ("replay", "pretrained")
METHODS = ("raw", "rule", "m2i", "strive", "cat1", "cat5")
LIMIT = 3
RENDER_SPECS = (
    {"generator": "cat5", "seeds": "generation"},
    {"generator": "raw", "seeds": "generation"},
    {"generator": "cat1", "seeds": "eval"},
)


def generation_csv(bank, out: Path) -> str:
    """`episodes.csv` of the benchmark on `LIMIT` test scenes, without its wall-time columns and the realism and
    opponent-type columns added after the references were written (new columns only: every older one must keep its
    value)."""
    from catbench.bench.generation import WALL_TIME_COLUMNS, GenerationConfig, run_generation
    from catbench.bench.realism import REALISM_COLUMNS, VERDICT_COLUMNS

    config = GenerationConfig(agents=AGENTS, methods=METHODS, seed=0, limit=LIMIT, workers=1)
    result = run_generation(bank, out, config, progress=False)
    with open(result.out / "episodes.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    skip = set(WALL_TIME_COLUMNS) | set(REALISM_COLUMNS) | set(VERDICT_COLUMNS) | {"opponent_type"}
    return _csv([{k: v for k, v in r.items() if k not in skip} for r in rows])


def eval_csv(bank) -> str:
    """`evaluate`'s episodes of the pretrained agent, one and two safety-critical rounds."""
    import tempfile

    from catbench.agents import get_agent
    from catbench.bench.episodes import EVAL_COLUMNS
    from catbench.bench.evaluate import evaluate
    from catbench.io import write_csv

    text = ""
    with tempfile.TemporaryDirectory() as scratch:
        for rounds in (1, 2):
            result = evaluate(get_agent("pretrained"), bank, "test", seed=0, limit=LIMIT, sc_rounds=rounds)
            text += write_csv(Path(scratch) / "episodes.csv", EVAL_COLUMNS, result.episodes).read_text()
    return text


def _csv(rows: list[dict[str, str]]) -> str:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return text.getvalue()


def _digest(traffic) -> dict[str, object] | None:
    """The traffic of one rendered episode: its label, seed and opponent, and the override's futures (rounded to
    the float32 resolution of positions in metres)."""
    if traffic is None:
        return None
    override = traffic.override
    futures = None if override is None else [
        {"agent": int(f.agent), "frames": [int(x) for x in f.frames], "valid": [bool(v) for v in f.valid],
         **{k: [round(float(v), 4) for v in getattr(f, k)] for k in ("x", "y", "yaw")}}
        for f in override.futures
    ]  # fmt: skip
    extra = None if override is None else {"remove": list(override.remove), "adversarial": override.adversarial}
    return {"label": traffic.label, "seed": int(traffic.seed), "opponent": int(traffic.opponent),
            "futures": futures, "override": extra}  # fmt: skip


def render_digests(bank) -> list[dict[str, object]]:
    """`episode_traffic` of the first test scene for `RENDER_SPECS`, against the pretrained agent."""
    from catbench.env.drive import CATDriveEnv
    from catbench.render.episode import EpisodeSpec, episode_traffic, load_agent

    sid = bank.ids("test")[0]
    agent = load_agent("pretrained")
    env = CATDriveEnv(bank, split=None, ego_control=agent.ego_control, scenario_ids=[sid])
    out = []
    for spec in RENDER_SPECS:
        logged, generated = episode_traffic(env, agent, bank.load(sid), EpisodeSpec(sid, "pretrained", **spec))
        out.append({**spec, "logged": _digest(logged), "generated": _digest(generated)})
    env.close()
    return out


def _value(value: str):
    """A float where the CSV wrote one (a '.', an exponent, nan or inf), else the text itself (ints stay exact)."""
    try:
        return value if value.lstrip("-").isdigit() else float(value)
    except ValueError:
        return value


def _cell(value: str):
    """The reference cell: a float within float32 noise, anything else exactly."""
    v = _value(value)
    return pytest.approx(v, rel=1e-4, abs=1e-5, nan_ok=True) if isinstance(v, float) else v


def assert_rows_match(actual: str, expected: str, skip_method: str | None = None) -> None:
    """Same columns and rows; each cell as `_cell` (floats within float32 noise, everything else exact)."""
    rows = [list(csv.DictReader(io.StringIO(text))) for text in (actual, expected)]
    if skip_method is not None:
        rows = [[r for r in table if r.get("method") != skip_method] for table in rows]
    assert [list(t[0]) for t in rows] == [list(rows[1][0])] * 2 and len(rows[0]) == len(rows[1])
    for i, (mine, ref) in enumerate(zip(*rows, strict=True)):
        assert {k: _value(v) for k, v in mine.items()} == {k: _cell(v) for k, v in ref.items()}, f"row {i + 1}"


def test_generation_rows_are_unchanged(synthetic_bank, tmp_path):
    assert_rows_match(generation_csv(synthetic_bank, tmp_path / "gen"), GENERATION.read_text(), skip_method="strive")


def test_eval_rows_are_unchanged(synthetic_bank):
    assert_rows_match(eval_csv(synthetic_bank), EVALUATION.read_text())


def test_rendered_traffic_is_unchanged(synthetic_bank):
    expected = json.loads(RENDER.read_text())
    actual = json.loads(json.dumps(render_digests(synthetic_bank)))
    for mine, ref in zip(actual, expected, strict=True):
        for key in ("logged", "generated"):
            a, b = mine[key], ref[key]
            assert (a is None) == (b is None)
            if a is None:
                continue
            assert {k: a[k] for k in ("label", "seed", "opponent", "override")} == {
                k: b[k] for k in ("label", "seed", "opponent", "override")}
            assert (a["futures"] is None) == (b["futures"] is None)
            for fa, fb in zip(a["futures"] or [], b["futures"] or [], strict=True):
                assert (fa["agent"], fa["frames"], fa["valid"]) == (fb["agent"], fb["frames"], fb["valid"])
                for k in ("x", "y", "yaw"):
                    assert fa[k] == pytest.approx(fb[k], abs=1e-3)


def _regenerate() -> None:
    import tempfile

    from catbench.scenario.bank import Bank
    from catbench.scenario.synth import build_synthetic_bank

    with tempfile.TemporaryDirectory() as tmp:
        build_synthetic_bank(Path(tmp) / "bank", n=12, seed=0)  # the `synthetic_bank` fixture's bank
        bank = Bank(Path(tmp) / "bank")
        GENERATION.write_text(generation_csv(bank, Path(tmp) / "gen"))
        EVALUATION.write_text(eval_csv(bank))
        RENDER.write_text(json.dumps(render_digests(bank), indent=1) + "\n")


if __name__ == "__main__":
    sys.exit(_regenerate())

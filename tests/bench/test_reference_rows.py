"""Fixed per-episode rows of the generation benchmark, of `evaluate` and of the rendered episodes' traffic.

The references under tests/data/reference_rows/ were written before the attack rounds moved into
`catbench.bench.protocol`; a refactor of the rounds, the seeds or the traffic types must reproduce them exactly
(wall-time columns aside). Regenerate them only for a deliberate change of results:

    python tests/bench/test_reference_rows.py
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import sys
from pathlib import Path

import numpy as np

DATA = Path(__file__).resolve().parents[1] / "data" / "reference_rows"
GENERATION = DATA / "generation_episodes.csv"
EVALUATION = DATA / "eval_episodes.csv"
RENDER = DATA / "render_traffic.json"
AGENTS = ("replay", "pretrained")
METHODS = ("raw", "rule", "m2i", "strive", "cat1", "cat5")
LIMIT = 3
RENDER_SPECS = (
    {"generator": "cat5", "protocol": "generation"},
    {"generator": "raw", "protocol": "generation"},
    {"generator": "cat1", "protocol": "eval"},
)


def generation_csv(bank, out: Path) -> str:
    """`episodes.csv` of the benchmark on `LIMIT` test scenes, without its wall-time columns and the realism
    columns added after the references were written (new columns only: every older one must keep its value)."""
    from catbench.bench.generation import WALL_TIME_COLUMNS, GenerationConfig, run_generation
    from catbench.bench.realism import REALISM_COLUMNS

    config = GenerationConfig(agents=AGENTS, methods=METHODS, seed=0, limit=LIMIT, workers=1)
    result = run_generation(bank, out, config, progress=False)
    with open(result.out / "episodes.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    skip = set(WALL_TIME_COLUMNS) | set(REALISM_COLUMNS)
    return _csv([{k: v for k, v in r.items() if k not in skip} for r in rows])


def eval_csv(bank) -> str:
    """`evaluate`'s episodes of the pretrained agent, one and two safety-critical rounds."""
    from catbench.agents import get_agent
    from catbench.bench.evaluate import episodes_csv, evaluate

    text = ""
    for rounds in (1, 2):
        result = evaluate(get_agent("pretrained"), bank, "test", seed=0, limit=LIMIT, sc_rounds=rounds)
        text += episodes_csv(result.episodes).decode()
    return text


def _csv(rows: list[dict[str, str]]) -> str:
    text = io.StringIO()
    writer = csv.DictWriter(text, fieldnames=list(rows[0]), lineterminator="\n")
    writer.writeheader()
    writer.writerows(rows)
    return text.getvalue()


def _digest(traffic) -> dict[str, object] | None:
    if traffic is None:
        return None
    h = hashlib.sha256()
    override = traffic.override
    if override is not None:
        for f in override.futures:
            for array in (np.int64(f.agent), f.frames, f.x, f.y, f.yaw, f.valid):
                h.update(np.ascontiguousarray(array).tobytes())
        h.update(repr((override.remove, override.adversarial, override.label)).encode())
    return {"label": traffic.label, "seed": int(traffic.seed), "opponent": int(traffic.opponent),
            "override": None if override is None else h.hexdigest()}  # fmt: skip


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


def test_generation_rows_are_unchanged(synthetic_bank, tmp_path):
    assert generation_csv(synthetic_bank, tmp_path / "gen") == GENERATION.read_text()


def test_eval_rows_are_unchanged(synthetic_bank):
    assert eval_csv(synthetic_bank) == EVALUATION.read_text()


def test_rendered_traffic_is_unchanged(synthetic_bank):
    assert render_digests(synthetic_bank) == json.loads(RENDER.read_text())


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

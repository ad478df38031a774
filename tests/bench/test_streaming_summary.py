"""The run's summary one record at a time: a tally of counts scores as the raw values, and summarising more records
takes no more memory (issue 34: the driver's memory does not grow with the number of scenes)."""

from __future__ import annotations

import json
import tracemalloc

import numpy as np
import pytest
from scipy.stats import wasserstein_distance

from catbench.bench.generation import RESULTS, GenerationConfig, GenerationTally, index_records, iter_records
from catbench.bench.generation.records import read_record, repair_records, write_episodes_csv
from catbench.bench.generation.run import judged_rows, run_generation
from catbench.bench.realism import FEATURES, FeatureSample, SampleTally, realism_score, reference_sample, wasserstein
from catbench.bench.realism.score import FLAGS, histogram_likelihood

NO_FLAGS = dict.fromkeys(FLAGS)


def track(speed: list[float]) -> np.ndarray:
    """A track whose speed is `speed` and whose other features are 0."""
    values = np.zeros((len(FEATURES), len(speed)))
    values[FEATURES.index("speed")] = speed
    return values


def test_a_tally_keeps_each_value_once_with_its_count(monkeypatch):
    monkeypatch.setattr(SampleTally, "COMPACT_EVERY", 5)  # merge the buffer after nearly every track
    tally = SampleTally()
    for speed in ([1.0, 1.0], [2.0], [4.0, np.nan], [1.00004]):  # NaN is not measured; 1.00004 is 1.0 on the grid
        tally.add(track(speed), {**NO_FLAGS, "offroad": speed[0] > 3})
    sample = tally.sample()
    assert sample.values["speed"].tolist() == [1.0, 2.0, 4.0] and sample.counts["speed"].tolist() == [3, 1, 1]
    assert sample.flags["offroad"].tolist() == [False, False, False, True] and len(sample.flags["red_light"]) == 0
    # W1 to {0, 3}: |F_sample - F_ref| is 0.5 on [0, 1), 0.1 on [1, 2), 0.3 on [2, 3), 0.2 on [3, 4): 1.1 in all.
    ref = FeatureSample.pool([track([0.0, 3.0])], [NO_FLAGS])
    assert wasserstein(sample, ref)["speed"] == pytest.approx(1.1)


def test_a_tally_scores_as_the_raw_values_it_counts():
    rng = np.random.default_rng(0)
    tracks = [np.round(rng.normal(8.0, 3.0, (len(FEATURES), 30)), 4) for _ in range(40)]
    flags = [{**NO_FLAGS, "offroad": bool(i % 3 == 0), "collision_other": bool(i % 5 == 0)} for i in range(40)]
    ref = FeatureSample.pool([np.round(rng.normal(9.0, 2.0, (len(FEATURES), 30)), 4) for _ in range(20)],
                             [NO_FLAGS] * 20)  # fmt: skip
    raw = np.concatenate([t[FEATURES.index("speed")] for t in tracks])
    tally, binned = SampleTally(), SampleTally(binned=True)
    for t, f in zip(tracks, flags, strict=True):
        tally.add(t, f)
        binned.add(t, f)
    counted, bins = tally.sample(), binned.sample()
    assert wasserstein(counted, ref)["speed"] == pytest.approx(wasserstein_distance(raw, ref.values["speed"],
                                                                                    None, ref.counts["speed"]))
    weighted = histogram_likelihood(counted.values["speed"], ref.values["speed"], (0.0, 25.0, 10), 0.1,
                                    counted.counts["speed"], ref.counts["speed"])  # fmt: skip
    expanded = np.repeat(ref.values["speed"], ref.counts["speed"].astype(int))
    assert weighted == pytest.approx(histogram_likelihood(raw, expanded, (0.0, 25.0, 10)), rel=1e-12)
    assert realism_score(bins, ref)[0] == pytest.approx(realism_score(counted, ref)[0], rel=1e-12)
    assert bins.values["jerk"].size == 0  # no histogram: not kept
    assert sum(len(v) for v in bins.values.values()) <= 73  # at most one value per WOSAC bin


@pytest.fixture(scope="module")
def one_run(synthetic_bank, tmp_path_factory):
    """Raw data against replay on two synthetic train scenes: its config and results file."""
    config = GenerationConfig(methods=("raw",), agents=("replay",), split="train", seed=0, limit=2, workers=1)
    out = tmp_path_factory.mktemp("one")
    run_generation(synthetic_bank, out, config, progress=False)
    return config, out / RESULTS


def copies(source, path, n: int) -> list[str]:
    """A results file of `n` copies of the source's records, as scenes c0, c1, ...; their ids."""
    records = [r for _, r in iter_records(source)]
    with open(path, "w") as fh:
        for k in range(n):
            record = records[k % len(records)]
            fh.write(json.dumps({**record, "scene_id": f"c{k}", "scene_index": k}) + "\n")
    return [f"c{k}" for k in range(n)]


def summary_peak(config, path, ids, references, tmp_path) -> int:
    """tracemalloc's peak over index, judgement, tally and `episodes.csv` of the file's records."""
    tracemalloc.start()
    index = index_records(path, config, ids)
    tally = GenerationTally(config, references)
    write_episodes_csv(judged_rows(index, {}, tally.add), tmp_path / "episodes.csv")
    tally.summary(len(ids), {})
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    return peak


def test_summarising_8x_the_records_takes_no_more_memory(one_run, synthetic_bank, tmp_path, monkeypatch):
    config, source = one_run
    monkeypatch.setattr(SampleTally, "COMPACT_EVERY", 4096)  # its buffer's bound reached within the first 100
    references = {"vehicle": reference_sample(synthetic_bank)}
    few, many = tmp_path / "few.jsonl", tmp_path / "many.jsonl"
    few_ids, many_ids = copies(source, few, 100), copies(source, many, 800)
    summary_peak(config, few, few_ids, references, tmp_path)  # first calls' one-off imports and caches
    small, large = (summary_peak(config, p, i, references, tmp_path) for p, i in ((few, few_ids), (many, many_ids)))
    tracemalloc.start()
    held = [r for _, r in iter_records(many)][100:]  # what holding the extra 700 records costs
    holding = tracemalloc.get_traced_memory()[0]
    tracemalloc.stop()
    assert len(held) == 700 and large - small < 0.05 * holding, (small, large, holding)


def test_the_index_reads_back_each_record_in_csv_order(one_run, tmp_path):
    config, source = one_run
    path = tmp_path / "r.jsonl"
    ids = copies(source, path, 6)
    lines = path.read_bytes().splitlines(keepends=True)
    path.write_bytes(b"".join(lines[::-1]) + b'{"scene_id": "c9", "tor')  # completion order, then a torn write
    offsets = [o for o, _ in iter_records(path)]
    assert len(offsets) == 6 and offsets[1] == len(lines[-1])
    with open(path, "rb") as fh:
        assert read_record(fh, offsets[1])["scene_id"] == "c4"
    index = index_records(path, config, ids[:4])
    assert [r["scene_index"] for r in index.records()] == [0, 1, 2, 3]
    repair_records(path)
    assert path.read_bytes().endswith(b"\n") and len(path.read_bytes().splitlines()) == 6


def test_a_distributed_evaluation_reads_its_episodes_back_one_unit_at_a_time(synthetic_bank, tmp_path):
    from catbench.bench.evaluate import UnitEpisodes, eval_summary, evaluate, evaluate_units, make_agent
    from catbench.scenario.executor import Executor

    ids = synthetic_bank.ids(None)[:10]  # every split's: two units of 8 and 2 scenes
    units = evaluate_units(None, "idm", synthetic_bank, None, Executor(), tmp_path, seed=2, limit=10)
    alone = evaluate(make_agent(None, "idm"), synthetic_bank, seed=2, scenario_ids=ids)
    assert isinstance(units.episodes, UnitEpisodes) and len(units.episodes) == len(alone.episodes) == 20
    assert list(units.episodes) == list(alone.episodes) and units.summary == alone.summary
    assert eval_summary(iter(alone.episodes)) == alone.summary  # one pass: a generator will do

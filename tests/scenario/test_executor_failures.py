"""`raise_failures`: how per-unit failures reach the user (generation, eval, import and shard work share it)."""

from __future__ import annotations

import pytest

from catbench.errors import CatbenchError
from catbench.scenario.executor import raise_failures


def test_nothing_failed_raises_nothing():
    assert raise_failures([], 5, "unit") is None


def test_every_unit_failing_alike_is_one_error_as_it_is():
    failed = [(f"scene {k}", "--agent mine: unknown agent") for k in range(3)]
    with pytest.raises(CatbenchError, match=r"^--agent mine: unknown agent$"):
        raise_failures(failed, 3, "scene-agent task", "/out")


def test_some_failures_give_the_count_where_the_rest_is_kept_and_the_first_three():
    failed = [(f"scene {k}", f"broken {k}") for k in range(4)]
    expected = ("4 of 10 units failed (the others are kept in /out/units.jsonl; a rerun retries them): "
                "scene 0: broken 0; scene 1: broken 1; scene 2: broken 2")  # fmt: skip
    with pytest.raises(CatbenchError) as err:
        raise_failures(failed, 10, "unit", "/out/units.jsonl")
    assert str(err.value) == expected


def test_failures_that_differ_are_listed_even_when_every_unit_failed():
    with pytest.raises(CatbenchError, match=r"^2 of 2 shards failed: shard 0: a; shard 1: b$"):
        raise_failures([("shard 0", "a"), ("shard 1", "b")], 2, "shard")

"""Realism-aware CAT (`realistic_only`): the judge's unrealistic candidates are rejected before the choice, with the
filters' fallbacks; without the option CAT is unchanged (tests/bench/test_reference_rows.py)."""

from __future__ import annotations

import numpy as np
import pytest

from catbench.adversary import get_generator
from catbench.constants import DT, N_FRAMES

T = np.arange(N_FRAMES) * DT


class Judge:
    """Calls candidates unrealistic by index, and counts its calls (the verdicts are scene-only: memoised)."""

    def __init__(self, *unrealistic: int):
        self.unrealistic_ids, self.calls = set(unrealistic), 0

    def unrealistic(self, scenario, agent, cand_xyyaw):
        self.calls += 1
        return np.array([i in self.unrealistic_ids for i in range(len(cand_xyyaw))])


@pytest.fixture
def attack(scene, fixed_prior):
    """The ego drives along y = 0; candidate 0 meets it at ~2.4 s, candidate 1 waits on its road (hit later),
    candidate 2 stays away (no hit)."""
    s = scene([{"x": 10.0 * (T - 1.0), "y": 0.0}, {"x": 40.0, "y": 30.0 - 8.0 * (T - 1.0)}])
    early = np.stack([np.full(80, 40.0), 30.0 - 7.5 * (T[11:] - 1.0)], -1)
    late = np.stack([np.full(80, 60.0), np.full(80, 1.0)], -1)
    away = np.stack([np.full(80, 40.0), np.full(80, 30.0)], -1)

    def run(candidates, judge=None):
        prior = fixed_prior(np.stack(candidates), np.full(len(candidates), 1.0 / len(candidates)))
        options = {"realistic_only": True, "realism": judge} if judge is not None else {}
        gen = get_generator("cat", prior=prior, kinematic_tracking=False, **options)
        return gen, gen.generate(s, None, np.random.default_rng(0))

    run.scene = s
    return run, (early, late, away)


def test_unrealistic_candidates_are_not_chosen(attack):
    run, (early, late, away) = attack
    assert run([early, late])[1].candidate == 0
    judge = Judge(0)
    gen, plan = run([early, late], judge)
    assert plan.candidate == 1 and not plan.extra["fallback"]
    assert plan.extra["n_unrealistic"] == 1 and plan.extra["realistic"]
    assert gen.generate(run.scene, None, np.random.default_rng(0)).candidate == 1
    assert judge.calls == 1  # the verdicts of a scene's candidates are memoised with them


def test_fallbacks_as_the_filters(attack):
    run, (early, late, away) = attack
    # Only the unrealistic candidate hits: the closest realistic one is the fallback (the attack is given up).
    _, plan = run([early, away], Judge(0))
    assert plan.candidate == 1 and plan.extra["fallback"]
    # Every candidate unrealistic: the verdicts are ignored, as CAT chooses without them.
    _, plan = run([early, late], Judge(0, 1))
    assert plan.candidate == 0 and not plan.extra["realistic"]


def test_realistic_only_needs_a_judge(fixed_prior):
    with pytest.raises(ValueError, match="realistic_only needs realism="):
        get_generator("cat", prior=fixed_prior(np.zeros((1, 80, 2)), np.ones(1)), realistic_only=True)

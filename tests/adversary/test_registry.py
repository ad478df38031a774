"""The generator registry: lazy factories, one registration makes a benchmark method, no torch at import."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from catbench.adversary import (
    GENERATORS,
    AdversarialPlan,
    MethodSpec,
    benchmark_methods,
    get_generator,
    register_generator,
    unregister_generator,
)
from catbench.adversary.plan import logged_plan


class StayLogged:
    """A newcomer's generator: the logged future under its own name (the harness, not the attack, is tested)."""

    def __init__(self, prior: object | None = None, name: str = "stay_logged_test"):
        self.name = name

    def generate(self, scenario, ego_buffer, rng) -> AdversarialPlan:
        return logged_plan(scenario, method=self.name)


@pytest.fixture
def newcomer():
    register_generator("stay_logged_test", StayLogged, label="Stays logged (test)")
    yield "stay_logged_test"
    unregister_generator("stay_logged_test")
    assert "stay_logged_test" not in GENERATORS and "stay_logged_test" not in benchmark_methods()


def test_importing_the_buffer_leaves_torch_unloaded():
    code = "import sys; from catbench.adversary import EgoRolloutBuffer; print('torch' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_built_in_methods_pair_names_with_generators_rounds_and_labels():
    methods = benchmark_methods()
    assert list(methods)[:6] == ["raw", "rule", "m2i", "strive", "cat1", "cat5"]
    cat5 = methods["cat5"]
    assert (cat5.generator, dict(cat5.options), cat5.rounds, cat5.label) == ("cat", {"n_ego": 5}, 5, "CAT (N=5)")
    assert methods["raw"].label == "Raw data" and "cat" not in methods  # cat runs as its variants only
    assert get_generator("open_loop").config.open_loop and get_generator("open_loop").name == "open_loop"


def test_one_registration_makes_a_benchmark_method(newcomer):
    from catbench.bench.generation import METHODS, GenerationConfig

    spec = METHODS[newcomer]
    assert (spec.generator, spec.rounds, spec.label) == (newcomer, 1, "Stays logged (test)")
    assert isinstance(get_generator(newcomer), StayLogged)
    assert GenerationConfig(methods=(newcomer,), agents=("replay",)).validate().spec(newcomer) == spec


def test_a_registered_generator_runs_in_bench_generation(newcomer, tmp_path, capsys):
    from catbench.cli import main

    rc = main(["bench", "generation", "--methods", newcomer, "--agents", "replay", "--limit", "1",
               "--out", str(tmp_path), "--no-progress"])  # fmt: skip
    assert rc == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["methods"][newcomer]["label"] == "Stays logged (test)"
    assert summary["methods"][newcomer]["agents"]["replay"]["attack_success_rate"] == 0.0  # the log never crashes


def test_registration_errors_name_the_problem(newcomer):
    with pytest.raises(ValueError, match="already registered"):
        register_generator(newcomer, StayLogged)
    with pytest.raises(ValueError, match="name another generator"):
        register_generator("another_test", StayLogged, methods=(benchmark_methods()["cat5"],))
    with pytest.raises(ValueError, match="method.*cat5.*already exist"):
        register_generator("another_test", StayLogged, methods=(MethodSpec("cat5", "another_test"),))
    assert "another_test" not in GENERATORS
    with pytest.raises(ValueError, match="not registered"):
        unregister_generator("never_registered_test")
    with pytest.raises(ValueError, match="unknown generator 'nope'"):
        get_generator("nope")

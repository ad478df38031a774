"""Shared fixtures: the WOMD scenes (fail, not skip, under CI=true when missing) and a small synthetic bank."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from catbench.constants import SCENARIOS_ENV_VAR

REPO = Path(__file__).resolve().parents[1]
WOMD_ARCHIVE = REPO.parent / "shared" / "data" / "womd_cat500" / "raw_scenes_500.tar.xz"


def womd_source_path() -> Path | None:
    env = os.environ.get(SCENARIOS_ENV_VAR)
    for candidate in (Path(env) if env else None, WOMD_ARCHIVE):
        if candidate is not None and candidate.exists():
            return candidate
    return None


@pytest.fixture(scope="session")
def womd_source() -> Path:
    """The CAT paper's 500 WOMD scenes; missing scenes fail the test under CI=true and skip it elsewhere."""
    path = womd_source_path()
    if path is None:
        message = f"WOMD scenes not found (looked at ${SCENARIOS_ENV_VAR} and {WOMD_ARCHIVE})"
        if os.environ.get("CI") == "true":
            pytest.fail(message)
        pytest.skip(message)
    return path


@pytest.fixture(scope="session")
def womd_bank(womd_source: Path, tmp_path_factory: pytest.TempPathFactory):
    """The WOMD scenes imported once per test session."""
    from catbench.scenario.bank import Bank
    from catbench.scenario.importer import import_scenes

    out = tmp_path_factory.mktemp("womd") / "bank"
    import_scenes(womd_source, out, progress=False)
    return Bank(out)


@pytest.fixture(scope="session")
def synthetic_bank(tmp_path_factory: pytest.TempPathFactory):
    """A small synthetic bank (every layout at least twice), built once per test session."""
    from catbench.scenario.bank import Bank
    from catbench.scenario.synth import build_synthetic_bank

    out = tmp_path_factory.mktemp("synth") / "bank"
    build_synthetic_bank(out, n=12, seed=0)
    return Bank(out)


@pytest.fixture(scope="session")
def ray_instance():
    """A local Ray instance of 2 CPUs for the session (commands use it rather than start their own), shut down at
    its end; CI installs the `ray` extra, so there a missing Ray fails the tests that need it instead of skipping."""
    if os.environ.get("CI") != "true":
        pytest.importorskip("ray")
    from catbench.scenario.executor import ray_session

    with ray_session(None, 2) as ray:
        yield ray


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch) -> None:
    """Tests never read or write the user's catbench cache."""
    monkeypatch.setenv("CATBENCH_CACHE", str(tmp_path_factory.getbasetemp() / "cache"))


@pytest.fixture
def tiny_cvae_config():
    """A CVAE config small enough to build, train and optimise in milliseconds (prior and adversary tests)."""
    from catbench.prior.cvae import CVAEConfig

    return CVAEConfig(
        hidden=16,
        heads=2,
        layers=1,
        latent=4,
        knots=9,
        decoder_hidden=32,
        max_lane_chunks=8,
        max_edge_chunks=4,
        max_neighbours=4,
    )

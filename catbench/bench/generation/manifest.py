"""Provenance of a run: each method's full options and the weight files, checked on resume (`run.json`)."""

from __future__ import annotations

import dataclasses
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from catbench.bench.generation.config import RUN_FORMAT, RUN_MANIFEST, GenerationConfig
from catbench.bench.generation.summary import json_safe
from catbench.errors import CatbenchError
from catbench.io import write_atomic
from catbench.scenario.bank import Bank


def generator_options(config: GenerationConfig) -> dict[str, Any]:
    """Per method: generator name, rounds and the full option set (the generator's config where it has one)."""
    from catbench.adversary import get_generator

    out = {}
    for method in config.methods:
        spec = config.spec(method)
        gen = get_generator(spec.generator, **spec.options)
        full = dataclasses.asdict(gen.config) if dataclasses.is_dataclass(getattr(gen, "config", None)) else {}
        out[method] = json_safe(
            {"generator": spec.generator, "rounds": spec.rounds, "options": {**full, **dict(spec.options)}}
        )
    return out


def _sha256(path: Path) -> str | None:
    import hashlib

    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return None


def weight_digests(config: GenerationConfig) -> dict[str, str | None]:
    """sha256 of the weight files the run's generators (those not given a `prior=`) and agents load by default,
    as their registry entries declare them (`catbench.registry.Entry.weights`), so a resumed run never mixes
    results of different weights."""
    from catbench.adversary import GENERATORS
    from catbench.agents.registry import AGENTS

    entries = [GENERATORS[s.generator] for s in map(config.spec, config.methods) if "prior" not in s.options]
    entries += [AGENTS[a] for a in config.agents]
    return {key: _sha256(path) for entry in entries for key, path in entry.weight_files().items()}


def check_available(config: GenerationConfig) -> dict[str, Any]:
    """Build every agent and generator once, so that a missing weight file fails before any work, naming it;
    returns `generator_options(config)`."""
    from catbench.agents import get_agent

    for name in config.agents:
        try:
            get_agent(name)
        except (OSError, ValueError, ImportError) as err:
            raise CatbenchError(f"agent {name!r} is not available: {err}") from None
    try:
        return generator_options(config)
    except (OSError, ImportError) as err:
        raise CatbenchError(f"a generator is not available: {err}") from None


def make_manifest(bank: Bank, config: GenerationConfig, options: Mapping[str, Any]) -> dict[str, Any]:
    return {
        "format": RUN_FORMAT,
        "bank_sha256": bank.sha256,
        "split": config.split,
        "seed": int(config.seed),
        "methods": {m: options[m] for m in config.methods},
        "weights": weight_digests(config),
        "drive": json_safe(dict(config.drive)),
    }


def check_manifest(out: Path, manifest: Mapping[str, Any]) -> None:
    """Refuse to mix runs: an existing `run.json` must agree on bank, split, seed and each method present."""
    path = out / RUN_MANIFEST
    if path.exists():
        old = json.loads(path.read_text())
        for key in ("format", "bank_sha256", "split", "seed", "drive"):
            if old.get(key, {} if key == "drive" else None) != manifest[key]:
                raise CatbenchError(
                    f"{path}: field {key!r} is {old.get(key)!r}, this run has {manifest[key]!r}; use a fresh --out"
                )
        for method, opts in manifest["methods"].items():
            if method in old.get("methods", {}) and old["methods"][method] != opts:
                raise CatbenchError(f"{path}: method {method!r} ran with other options there; use a fresh --out")
        for name, digest in manifest["weights"].items():
            if name in old.get("weights", {}) and old["weights"][name] != digest:
                raise CatbenchError(f"{path}: the {name} weights changed since that run; use a fresh --out")
        merged = {
            **old,
            "methods": {**old.get("methods", {}), **manifest["methods"]},
            "weights": {**old.get("weights", {}), **manifest["weights"]},
        }
    else:
        merged = dict(manifest)
    write_atomic(path, (json.dumps(merged, indent=1, sort_keys=True) + "\n").encode())

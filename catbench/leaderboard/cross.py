"""`leaderboard cross`: every generator submission against every policy submission's agent.

The generation benchmark is run once per (generator, policy) pair on the first named bank's split, with the
generator exactly as submitted (its options and weights checked as `verify` checks them) and the policy as its
agent: a registered agent name (`method.parameters.agent`) or the policy file (`artifacts.path`, checked against
`artifacts.sha256`). Each cell is the attack success over the policy's judged episodes with its Wilson interval.
The matrix is written to `ROOT/cross.json` (`CrossMatrix`), which `leaderboard render` puts on the board.
"""

from __future__ import annotations

import dataclasses
import tempfile
from collections.abc import Sequence
from pathlib import Path

from catbench.errors import CatbenchError
from catbench.leaderboard.board import CROSS_FILE, load_submissions
from catbench.leaderboard.schema import CrossCell, CrossMatrix, GeneratorSubmission, PolicySubmission
from catbench.leaderboard.verify import check_parameters, generator_spec
from catbench.scenario.bank import Bank


def policy_agent(sub: PolicySubmission, root: Path) -> str:
    """The registry name that drives this policy: its registered agent, or its policy file registered under
    "leaderboard:<name>" once its sha256 matches the submission's."""
    from catbench.agents import agent_names, register_agent
    from catbench.agents.rl import TD3Agent
    from catbench.leaderboard.trust import file_sha256, repo_path

    agent = sub.method.parameters.get("agent")
    if isinstance(agent, str) and agent in agent_names():
        return agent
    if sub.artifacts.path is None or sub.artifacts.sha256 is None:
        raise CatbenchError(f"policy {sub.method.name}: needs method.parameters.agent or artifacts.path and sha256")
    path = repo_path(sub.artifacts.path, f"policy {sub.method.name}: $.artifacts.path")
    digest = file_sha256(path) if path.is_file() else None
    if digest != sub.artifacts.sha256:
        raise CatbenchError(f"policy {sub.method.name}: {path} has sha256 {digest}, the submission says "
                            f"{sub.artifacts.sha256}")  # fmt: skip
    name = f"leaderboard:{sub.method.name}"
    register_agent(name, lambda: TD3Agent(path), replace=True)
    return name


def cross_cell(
    gen: GeneratorSubmission, agent: str, policy: str, bank: Bank, seed: int, limit: int | None
) -> CrossCell:
    """One generator against one agent: the generation benchmark in this process (the agent may be registered here
    only), on the generator submission's split."""
    from catbench.bench.episodes import load_episodes
    from catbench.bench.generation import GenerationConfig, run_generation
    from catbench.bench.stats import wilson_interval

    spec, custom = generator_spec(dict(gen.method.parameters))
    config = GenerationConfig(split=gen.benchmark.split, agents=(agent,), methods=(spec.name,), seed=seed,
                              limit=limit, workers=1, custom_methods={spec.name: spec} if custom else {})  # fmt: skip
    check_parameters(gen, dataclasses.replace(config, agents=tuple(gen.metrics.agents)).validate())
    with tempfile.TemporaryDirectory(prefix="catbench-cross-") as tmp:
        run_generation(bank, tmp, config.validate(), progress=True)
        table = load_episodes(tmp)
    final = table[table["final"]]["attack_success"]
    k, n = int(final.sum()), int(len(final))
    return CrossCell(generator=gen.method.name, policy=policy, attack_success_rate=k / n,
                     attack_success_ci95=wilson_interval(k, n), n=n)  # fmt: skip


def run_cross(root: Path, banks: Sequence[Bank], seed: int = 0, limit: int | None = None) -> CrossMatrix:
    """Cross every generator with every policy submission on the first named bank; writes `root/cross.json`."""
    from catbench.io import write_atomic

    bank = banks[0]
    subs = [s for s in load_submissions(root, banks) if s.benchmark.bank_sha256 == bank.sha256]
    gens = [s for s in subs if isinstance(s, GeneratorSubmission)]
    pols = [s for s in subs if isinstance(s, PolicySubmission)]
    if not gens or not pols:
        raise CatbenchError(f"{root}/submissions: cross needs a generator and a policy submission on bank "
                            f"{bank.sha256[:12]}… (found {len(gens)} and {len(pols)})")  # fmt: skip
    splits = {s.benchmark.split for s in subs}
    if len(splits) != 1:
        raise CatbenchError(f"{root}/submissions: submissions on bank {bank.sha256[:12]}… mix splits {sorted(splits)}")
    agents = {p.method.name: policy_agent(p, root) for p in pols}
    cells = [cross_cell(g, agents[p.method.name], p.method.name, bank, seed, limit) for g in gens for p in pols]
    matrix = CrossMatrix(schema_version=1, bank_sha256=bank.sha256, split=splits.pop(), seed=seed, limit=limit,
                         cells=cells)  # fmt: skip
    write_atomic(root / CROSS_FILE, (matrix.model_dump_json(indent=1) + "\n").encode())
    return matrix

"""One (scene, agent) task: drive the log, then every method's rounds, appending each unit's result."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from catbench.adversary.loop import Round, generation_attack, unit_seeds
from catbench.agents import Agent
from catbench.bench.generation.config import RESULTS, GenerationConfig
from catbench.bench.generation.records import append_record, attack_outcome, episode_record, save_trajectories
from catbench.bench.runner import Episode, attack_rounds, run_episode
from catbench.errors import CatbenchError
from catbench.scenario.bank import Bank
from catbench.scenario.types import Scenario


class Worker:
    """Per-process state: the bank, one env per ego-control mode, agents and generators built once."""

    def __init__(self, bank_path: str, config: GenerationConfig, scenario_ids: Sequence[str], out: str):
        import torch

        torch.set_num_threads(1)
        self.bank = Bank(bank_path)
        self.config = config
        self.ids = list(scenario_ids)
        self.out = Path(out)
        self._envs: dict[str, Any] = {}
        self._agents: dict[str, Any] = {}
        self._generators: dict[str, Any] = {}

    def env(self, ego_control: str):
        if ego_control not in self._envs:
            from catbench.env.drive import CATDriveEnv

            self._envs[ego_control] = CATDriveEnv(
                self.bank, split=None, config=dict(self.config.drive) or None, ego_control=ego_control,
                scenario_ids=self.ids,
            )  # fmt: skip
        return self._envs[ego_control]

    def agent(self, name: str):
        if name not in self._agents:
            from catbench.agents import get_agent

            self._agents[name] = get_agent(name)
        return self._agents[name]

    def generator(self, method: str):
        if method not in self._generators:
            from catbench.adversary import get_generator

            spec = self.config.spec(method)
            self._generators[method] = get_generator(spec.generator, **spec.options)
        return self._generators[method]

    def require_registered(self, agent_name: str, methods: Sequence[str]) -> None:
        """Refuse, in one line, parts the starting process knew and this one does not: a spawned worker imports
        only the installed plug-ins (entry points), not modules the command line imported by hand."""
        from catbench.agents import agent_names
        from catbench.bench.generation.config import METHODS

        missing = [f"method {m!r}" for m in methods if m not in METHODS and m not in self.config.custom_methods]
        missing += [] if agent_name in agent_names() else [f"agent {agent_name!r}"]
        if missing:
            raise CatbenchError(f"{', '.join(missing)} not registered in a worker process: install the plug-in "
                                "through an entry point (docs/extending.md) or run with --workers 1")  # fmt: skip

    def run(self, scene_index: int, scenario_id: str, agent_name: str, methods: Sequence[str]) -> list[str]:
        """Run the methods of one (scene, agent) and append each result; returns the methods done."""
        self.require_registered(agent_name, methods)
        agent = self.agent(agent_name)
        env = self.env(agent.ego_control)
        scenario = env.load_scenario(scenario_id)
        _, log_seed = unit_seeds(self.config.seed, scenario_id, agent_name, "log", 0)
        log = run_episode(env, agent, scenario_id, log_seed, None)
        done = []
        for method in methods:
            record = {"scene_id": scenario_id, "scene_index": scene_index, "agent": agent_name, "method": method}
            try:
                rows, last, realism = self.rounds(scenario, scene_index, agent, agent_name, method, log)
                record.update({"rows": rows, "error": None, **realism})
            except CatbenchError as err:
                record.update({"rows": [], "error": str(err), "realism": None, "realism_s": 0.0})
                last = None
            if self.config.plots and last is not None:
                save_trajectories(self.out, scenario_id, agent_name, method, last.episode.trajectory, last.plan)
            append_record(self.out / RESULTS, record)
            done.append(method)
        return done

    def rounds(self, scenario: Scenario, scene_index: int, agent: Agent, agent_name: str, method: str,
               log: Episode) -> tuple[list[dict[str, Any]], Round | None, dict[str, Any]]:  # fmt: skip
        """One method's episode rows against the logged episode `log` (`catbench.bench.runner`), its last round,
        and {"realism": the judged plan's stored features, "realism_s": seconds the realism pass took}."""
        from catbench.adversary.plausibility import plan_plausibility, played_offroad
        from catbench.bench.realism import episode_realism
        from catbench.scenario.types import LANE_TYPES

        spec = self.config.spec(method)
        segments = scenario.road_map.edge_segments()
        lanes = scenario.road_map.segments(LANE_TYPES)
        attack = generation_attack(self.config.seed, scenario.scenario_id, agent_name, method, spec.rounds)
        env = self.env(agent.ego_control)
        rows: list[dict[str, Any]] = []
        last, realism = None, {"realism": None, "realism_s": 0.0}
        for last in attack_rounds(env, agent, scenario, self.generator(method), attack, log):
            row, plan = last.episode.row, last.plan
            started = time.perf_counter()
            so_far = {**row.as_record(), **attack_outcome(scenario, plan, row)}
            columns, stored = episode_realism(scenario, plan, so_far, last.episode.trajectory, (segments, lanes))
            realism = {"realism": stored, "realism_s": realism["realism_s"] + time.perf_counter() - started}
            rows.append(episode_record(
                scenario, last, scene_index=scene_index, agent=agent_name, method=method,
                final=last.index == spec.rounds, plaus=plan_plausibility(scenario, plan, segments),
                offroad_played=played_offroad(scenario, plan, row.frames, segments), realism=columns,
            ))  # fmt: skip
        return rows, last, realism

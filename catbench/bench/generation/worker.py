"""One (scene, agent) task: drive the log, then every method's rounds, appending each unit's result."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from catbench.agents import Agent
from catbench.bench.generation.config import RESULTS, GenerationConfig
from catbench.bench.generation.records import append_record, episode_record, save_trajectories
from catbench.bench.protocol import Episode, Round, attack_rounds, generation_attack, run_episode, unit_seeds
from catbench.scenario.bank import Bank
from catbench.scenario.types import Scenario, ScenarioError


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

    def run(self, scene_index: int, scenario_id: str, agent_name: str, methods: Sequence[str]) -> list[str]:
        """Run the methods of one (scene, agent) and append each result; returns the methods done."""
        agent = self.agent(agent_name)
        env = self.env(agent.ego_control)
        scenario = env.load_scenario(scenario_id)
        _, log_seed = unit_seeds(self.config.seed, scenario_id, agent_name, "log", 0)
        log = run_episode(env, agent, scenario_id, log_seed, None)
        done = []
        for method in methods:
            record = {"scene_id": scenario_id, "scene_index": scene_index, "agent": agent_name, "method": method}
            try:
                rows, last = self.rounds(scenario, scene_index, agent, agent_name, method, log)
                record.update({"rows": rows, "error": None})
            except ScenarioError as err:
                record.update({"rows": [], "error": str(err)})
                last = None
            if self.config.plots and last is not None:
                save_trajectories(self.out, scenario_id, agent_name, method, last.episode.trajectory, last.plan)
            append_record(self.out / RESULTS, record)
            done.append(method)
        return done

    def rounds(self, scenario: Scenario, scene_index: int, agent: Agent, agent_name: str, method: str,
               log: Episode) -> tuple[list[dict[str, Any]], Round | None]:  # fmt: skip
        """One method's episode rows against the logged episode `log` (`catbench.bench.protocol`), and its last
        round."""
        from catbench.adversary.plausibility import plan_plausibility, played_offroad

        spec = self.config.spec(method)
        segments = scenario.road_map.edge_segments()
        attack = generation_attack(self.config.seed, scenario.scenario_id, agent_name, method, spec.rounds)
        env = self.env(agent.ego_control)
        rows: list[dict[str, Any]] = []
        last = None
        for last in attack_rounds(env, agent, scenario, self.generator(method), attack, log):
            row, plan = last.episode.row, last.plan
            plaus = plan_plausibility(scenario, plan, segments)
            record = episode_record(
                scenario, scene_index, agent_name, method, last.index, last.index == spec.rounds, last.seed, row,
                plan, plaus, (last.gen_time_s, last.gen_cpu_s), last.n_buffered,
            )  # fmt: skip
            record["offroad_played"] = played_offroad(scenario, plan, row.frames, segments)
            rows.append(record)
        return rows, last

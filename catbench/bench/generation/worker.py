"""One (scene, agent) task: drive the log, then every method's rounds, appending each unit's result."""

from __future__ import annotations

import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from catbench.bench.generation.config import BUFFER_SIZE, RESULTS, GenerationConfig, unit_seeds
from catbench.bench.generation.records import append_record, episode_record, save_trajectories
from catbench.scenario.bank import Bank
from catbench.scenario.types import ScenarioError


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

    def drive(self, env, agent, scenario_id: str, seed: int, traffic) -> tuple[Any, np.ndarray]:
        from catbench.agents import drive_env
        from catbench.bench.rollout import run_episode

        row = run_episode(env, agent, scenario_id, seed, {"traffic": traffic})
        return row, drive_env(env).sim.ego_trajectory()

    def run(self, scene_index: int, scenario_id: str, agent_name: str, methods: Sequence[str]) -> list[str]:
        """Run the methods of one (scene, agent) and append each result; returns the methods done."""
        from catbench.adversary import EgoRolloutBuffer
        from catbench.adversary.plausibility import plan_plausibility, played_offroad

        cfg = self.config
        agent = self.agent(agent_name)
        env = self.env(agent.ego_control)
        scenario = env.load_scenario(scenario_id)
        segments = scenario.road_map.edge_segments()
        _, log_seed = unit_seeds(cfg.seed, scenario_id, agent_name, "log", 0)
        log_row, log_traj = self.drive(env, agent, scenario_id, log_seed, None)
        done = []
        for method in methods:
            spec = cfg.spec(method)
            generator = self.generator(method)
            buffer = EgoRolloutBuffer(BUFFER_SIZE)
            buffer.add_episode(scenario_id, log_traj)
            rows, plan, traj = [], None, log_traj
            error = None
            try:
                for round_ in range(1, spec.rounds + 1):
                    rng, episode_seed = unit_seeds(cfg.seed, scenario_id, agent_name, method, round_)
                    n_buffered = buffer.count(scenario_id)
                    start, cpu_start = time.perf_counter(), time.process_time()
                    plan = generator.generate(scenario, buffer, rng)
                    gen_time = (time.perf_counter() - start, time.process_time() - cpu_start)
                    if plan.extra.get("unchanged") is True:
                        row, traj, episode_seed = log_row, log_traj, log_seed  # the log is the first rollout
                    else:
                        row, traj = self.drive(env, agent, scenario_id, episode_seed, plan.to_traffic(scenario))
                        buffer.add_episode(scenario_id, traj)
                    plaus = plan_plausibility(scenario, plan, segments)
                    record = episode_record(
                        scenario, scene_index, agent_name, method, round_, round_ == spec.rounds,
                        episode_seed, row, plan, plaus, gen_time, n_buffered,
                    )  # fmt: skip
                    record["offroad_played"] = played_offroad(scenario, plan, row.frames, segments)
                    rows.append(record)
            except ScenarioError as err:
                error, rows = str(err), []
            record = {"scene_id": scenario_id, "scene_index": scene_index, "agent": agent_name, "method": method}
            record.update({"rows": rows, "error": error})
            if cfg.plots and error is None and plan is not None:
                save_trajectories(self.out, scenario_id, agent_name, method, traj, plan)
            append_record(self.out / RESULTS, record)
            done.append(method)
        return done

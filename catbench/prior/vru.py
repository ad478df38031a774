"""The VRU motion prior: M candidate futures of pedestrians and cyclists, with the vehicle prior's contract.

The network, features, goal selection and mixture density are the traffic prior's (`catbench.prior.predictor`);
what differs is the targets it is trained on (the train split's pedestrian and cyclist tracks, `is_vru_target`) and a
configuration sized for walking and cycling speeds (`vru_prior_config`: a 30 m map window, kinematic goals from
0.5 m/s, NMS radii of about a metre, no on-road goal mask: pedestrians walk off the road). The agent type is one of
the network's inputs (a one-hot in the agent features), so one model can serve both types; `VRUPrior` also holds one
model per type. Which is better is measured on a held-out fold of the train split (`docs/vru.md`).

Shipped weights: `assets/prior/vru.pt` (trained on WOMD: Waymo's non-commercial terms apply,
`assets/prior/VRU_MODEL_CARD.md`); `$CATBENCH_VRU_PRIOR_WEIGHTS` selects another file.
"""

from __future__ import annotations

import functools
import os
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from catbench.constants import CURRENT_INDEX, N_FRAMES
from catbench.io import atomic_path
from catbench.prior.config import PriorConfig, TrainConfig
from catbench.prior.model import PriorNet
from catbench.prior.predictor import Forecast, Request, TrafficPrior
from catbench.scenario.types import AgentType, Scenario

VRU_TYPES = (AgentType.PEDESTRIAN, AgentType.CYCLIST)
TYPE_NAMES = {AgentType.PEDESTRIAN: "pedestrian", AgentType.CYCLIST: "cyclist"}
VRU_FORMAT = "catbench-vru-prior/1"
VRU_WEIGHTS_ENV_VAR = "CATBENCH_VRU_PRIOR_WEIGHTS"
VARIANTS = ("joint", "per_type")
"""`joint`: one model for both types (type as an input); `per_type`: one model trained on each type alone."""

MIN_FUTURE = 40
"""Valid future frames a training target needs (besides frames 10 and 90), as for the vehicle prior."""


def vru_prior_config() -> PriorConfig:
    """The traffic prior's configuration resized for pedestrians and cyclists (see the module docstring)."""
    return PriorConfig(
        max_lane_chunks=64, max_neighbours=16, map_radius=30.0, neighbour_radius=30.0,
        kin_speed_factors=(0.5, 0.75, 1.0, 1.25, 1.5), kin_abs_speeds=(0.5, 1.0, 1.5, 2.5, 4.0, 6.0),
        kin_yaw_rates=(0.0, -0.05, 0.05, -0.1, 0.1, -0.2, 0.2, -0.3, 0.3, -0.45, 0.45, -0.6, 0.6),
        nms_radius=1.0, nms_speed_scale=1.5, nms_lead=6, nms_lead_radius=1.5, onroad_goals=False, lane_routing=False,
    )  # fmt: skip


def vru_train_config(epochs: int = 200) -> TrainConfig:
    """The training schedule of the VRU prior: a goal target and teacher-forcing noise sized to walking speeds, and
    200 epochs (140 train targets make 3 steps an epoch; on the held-out fold 20 epochs left the pedestrians'
    minFDE@6 at 2.47 m, 200 brought it to 1.60 m)."""
    return TrainConfig(epochs=epochs, goal_sigma=0.5, goal_noise=0.3, interact_distance=2.0)


def is_vru_target(scenario: Scenario, agent: int, types: tuple[AgentType, ...] = VRU_TYPES) -> bool:
    """A training / evaluation target: a pedestrian or cyclist valid at frames 10 and 90 with `MIN_FUTURE` valid
    future frames."""
    return (
        AgentType(int(scenario.agent_type[agent])) in types
        and bool(scenario.valid[agent, CURRENT_INDEX])
        and bool(scenario.valid[agent, N_FRAMES - 1])
        and int(scenario.valid[agent, CURRENT_INDEX + 1 :].sum()) >= MIN_FUTURE
    )


def type_name(code: int) -> str:
    """'pedestrian' / 'cyclist'; any other type is an error naming it (the VRU prior forecasts VRUs only)."""
    try:
        return TYPE_NAMES[AgentType(int(code))]
    except (KeyError, ValueError):
        raise ValueError(f"VRU prior: agent type {int(code)} is not a pedestrian or cyclist") from None


@dataclass(frozen=True, eq=False)
class VRUPrior:
    """Pedestrian and cyclist forecasts from one model per type (the same object twice for the joint variant).

    Attributes:
      models: {"pedestrian": TrafficPrior, "cyclist": TrafficPrior}.
      variant: "joint" or "per_type".
      meta: training provenance (command, bank, targets, validation figures).
    """

    models: Mapping[str, TrafficPrior]
    variant: str
    meta: Mapping[str, object]

    def validate(self) -> VRUPrior:
        if set(self.models) != set(TYPE_NAMES.values()):
            raise ValueError(f"VRU prior: models must be {sorted(TYPE_NAMES.values())}, got {sorted(self.models)}")
        if self.variant not in VARIANTS:
            raise ValueError(f"VRU prior: variant must be one of {VARIANTS}, got {self.variant!r}")
        return self

    @property
    def config(self) -> PriorConfig:
        return self.models["pedestrian"].config

    def forecast_batch(self, requests: list[Request], num_modes: int | None = None) -> list[Forecast]:
        """Forecasts in request order; one network call per model."""
        out: list[Forecast | None] = [None] * len(requests)
        groups: dict[int, list[int]] = {}
        for i, r in enumerate(requests):
            groups.setdefault(id(self.models[type_name(r.scenario.agent_type[r.agent])]), []).append(i)
        for idx in groups.values():
            model = self.models[type_name(requests[idx[0]].scenario.agent_type[requests[idx[0]].agent])]
            for i, f in zip(idx, model.forecast_batch([requests[i] for i in idx], num_modes), strict=True):
                out[i] = f
        return [f for f in out if f is not None]

    def predict(self, scenario: Scenario, agent_index: int, num_modes: int = 32) -> tuple[np.ndarray, np.ndarray]:
        """(trajectories [M, 80, 3] x, y, yaw of frames 11..90 in the scenario frame, probs [M])."""
        f = self.forecast_batch([Request(scenario, agent_index)], num_modes)[0]
        return f.trajectories, f.probs

    def predict_batch(self, requests: list, num_modes: int = 32) -> list[tuple[np.ndarray, np.ndarray]]:
        reqs = [r if isinstance(r, Request) else Request(*r) for r in requests]
        return [(f.trajectories, f.probs) for f in self.forecast_batch(reqs, num_modes)]

    def log_likelihood(self, scenario: Scenario, agent_index: int, trajectory: np.ndarray,
                       mask: np.ndarray | None = None, num_modes: int = 32) -> float:  # fmt: skip
        """Log density (nats) of a VRU's frames 11..90 `trajectory` [80, >=2] under its M-mode mixture."""
        return self.forecast_batch([Request(scenario, agent_index)], num_modes)[0].log_likelihood(trajectory, mask)

    def save(self, path: str | Path) -> Path:
        """One file: each distinct model's config and weights, which model serves each type, and `meta`."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        names = {id(m): n for n, m in reversed(list(self.models.items()))}
        record = {
            "format": VRU_FORMAT,
            "variant": self.variant,
            "by_type": {t: names[id(m)] for t, m in self.models.items()},
            "models": {
                names[id(m)]: {"config": m.config.to_dict(), "state_dict": m.net.state_dict(), "meta": dict(m.meta)}
                for m in self.models.values()
            },
            "meta": dict(self.meta),
        }
        with atomic_path(path) as tmp:
            torch.save(record, tmp)
        return path

    @classmethod
    def load(cls, path: str | Path) -> VRUPrior:
        """Read a file written by `save` (`torch.load(weights_only=True)`: no code runs from it)."""
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"{path}: no VRU-prior weights there")
        record = torch.load(path, map_location="cpu", weights_only=True)
        if not isinstance(record, dict) or record.get("format") != VRU_FORMAT:
            raise ValueError(f"{path}: field 'format' must be {VRU_FORMAT!r}")
        built: dict[str, TrafficPrior] = {}
        for name, rec in record["models"].items():
            net = PriorNet(PriorConfig.from_dict(rec["config"]))
            net.load_state_dict(rec["state_dict"])
            built[name] = TrafficPrior(net, rec.get("meta"))
        models = {t: built[n] for t, n in record["by_type"].items()}
        return cls(models, record["variant"], record.get("meta", {})).validate()


def default_vru_weights_path() -> Path:
    """`$CATBENCH_VRU_PRIOR_WEIGHTS`, else `assets/prior/vru.pt` beside the `catbench` package (a checkout)."""
    env = os.environ.get(VRU_WEIGHTS_ENV_VAR)
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "assets" / "prior" / "vru.pt"


@functools.lru_cache(maxsize=1)
def _load_cached(path: str, mtime_ns: int) -> VRUPrior:
    return VRUPrior.load(path)


def load_default_vru_prior() -> VRUPrior:
    """The shipped VRU prior (loaded once per process and weights file); needs no WOMD data."""
    path = default_vru_weights_path()
    if not path.exists():
        raise FileNotFoundError(
            f"{path}: VRU-prior weights not found; set ${VRU_WEIGHTS_ENV_VAR} or run `python -m catbench prior train "
            "--prior vru`"
        )
    return _load_cached(str(path), path.stat().st_mtime_ns)


__all__ = [
    "VARIANTS",
    "VRUPrior",
    "VRU_TYPES",
    "default_vru_weights_path",
    "is_vru_target",
    "load_default_vru_prior",
    "type_name",
    "vru_prior_config",
    "vru_train_config",
]

"""The traffic prior's public interface: M-mode forecasts, their mixture density, conditional prediction, weights.

`TrafficPrior.forecast_batch` answers many `Request`s (any agents of any scenes, marginal or conditioned on an
influencer's future) in one network call; `predict`, `predict_batch`, `predict_conditional` and `log_likelihood`
are thin views of it. A `Forecast` is a mixture: mode m has probability `probs[m]` and, at each future frame and
axis of the target's frame, a Laplace density with location `mean_local` and scale `scale`. Its
`log_likelihood` is the log of that mixture density of a trajectory's positions (nats, over R^{2T}).

The shipped weights are `assets/prior/prior.pt` at the top of the repository (beside the package, not inside it, so
the WOMD-derived weights stay out of the code's wheel). `default_weights_path()` finds them from the package's
location in a checkout or an editable install; `$CATBENCH_PRIOR_WEIGHTS` overrides it.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from catbench.constants import N_FUTURE
from catbench.kinematics import moving_average_yaw
from catbench.prior.config import PriorConfig
from catbench.prior.features import MapChunks, map_chunks, stack, target_features, to_local, to_scene
from catbench.prior.metrics import RoadSide
from catbench.prior.model import PriorNet
from catbench.prior.nms import select_goals
from catbench.prior.routing import RoutingConfig, route_modes, scene_lanes
from catbench.prior.scene_cache import per_map
from catbench.prior.weights import load_record, save_record
from catbench.scenario.types import AgentType, RoadMap, Scenario

WEIGHTS_FORMAT = "catbench-prior/1"
WEIGHTS_ENV_VAR = "CATBENCH_PRIOR_WEIGHTS"
"""Environment variable naming a weights file to use instead of the shipped one."""


@dataclass(frozen=True)
class Request:
    """One forecast to make: `agent` of `scenario`, optionally given the future of `influencer`.

    Attributes:
      influencer_future: [80, 2] scene-frame positions of the influencer for frames 11..90 (NaN = unknown);
        None uses its logged future.
    """

    scenario: Scenario
    agent: int
    influencer: int | None = None
    influencer_future: np.ndarray | None = None


@dataclass(frozen=True)
class Forecast:
    """M modes of one agent's frames 11..90, most probable first.

    Attributes:
      trajectories: [M, 80, 3] float64 x, y (scene frame, m) and yaw (rad, from smoothed positions).
      probs: [M] float64, sum to 1.
      mean_local: [M, 80, 2] Laplace locations in the target frame (m).
      scale: [M, 80, 2] Laplace scales along the target frame's axes (m).
      goals_local: [M, 2] the selected goals (target frame).
      origin: [2] float64, heading: the target frame (the agent's frame-10 position and yaw).
    """

    trajectories: np.ndarray
    probs: np.ndarray
    mean_local: np.ndarray
    scale: np.ndarray
    goals_local: np.ndarray
    origin: np.ndarray
    heading: float

    def log_likelihood(self, trajectory: np.ndarray, mask: np.ndarray | None = None) -> float:
        """Log density (nats) of a trajectory [80, >=2] (scene frame) under the mixture; `mask` [80] drops frames.

        log p(y) = logsumexp_m [log probs_m + sum_t sum_axis (-log(2 b) - |y - mu| / b)] on the target frame's axes;
        the rotation to that frame has unit Jacobian, so this is also the density in the scene frame.
        """
        xy = np.asarray(trajectory, np.float64)[:, :2]
        if xy.shape != (N_FUTURE, 2):
            raise ValueError(f"trajectory must be [{N_FUTURE}, 2 or 3], got {list(np.shape(trajectory))}")
        m = np.ones(N_FUTURE, bool) if mask is None else np.asarray(mask, bool)
        local = to_local(xy, self.origin, self.heading)
        b = self.scale
        per = -np.log(2 * b) - np.abs(local[None] - self.mean_local) / b
        per = (per * m[None, :, None]).sum(axis=(1, 2)) + np.log(self.probs)
        top = per.max()
        return float(top + np.log(np.exp(per - top).sum()))


def batch_to_torch(batch: dict[str, np.ndarray]) -> dict[str, torch.Tensor]:
    """Network inputs from a stacked feature batch (frames and futures stay out of the network)."""
    out = {}
    for k, v in batch.items():
        if k in ("origin", "heading"):
            continue
        t = torch.from_numpy(np.ascontiguousarray(v))
        out[k] = t.float() if t.is_floating_point() else t
    return out


class TrafficPrior:
    """A trained `PriorNet` with its config, in evaluation mode; thread count is the caller's (torch's global)."""

    def __init__(self, net: PriorNet, meta: dict[str, object] | None = None):
        self.net = net.eval()
        self.meta = dict(meta or {})

    @property
    def config(self) -> PriorConfig:
        return self.net.config

    @classmethod
    def load(cls, path: str | Path) -> TrafficPrior:
        """Load weights written by `save` (tensors and plain data only: `torch.load(weights_only=True)`)."""
        record = load_record(path, WEIGHTS_FORMAT, "traffic-prior")
        net = PriorNet(PriorConfig.from_dict(record["config"]))
        net.load_state_dict(record["state_dict"])
        return cls(net, record.get("meta"))

    def save(self, path: str | Path, meta: dict[str, object] | None = None) -> Path:
        """Write the weights, config and `meta` atomically."""
        return save_record(
            path, WEIGHTS_FORMAT, self.config.to_dict(), self.net, meta if meta is not None else self.meta
        )

    def select(self, scores: np.ndarray, goals: np.ndarray, num: int, speed: float) -> np.ndarray:
        """NMS over one target's goals with radii scaled by `1 + speed / nms_speed_scale`."""
        c = self.config
        scale = 1.0 + speed / c.nms_speed_scale
        return select_goals(scores, goals, num, c.nms_radius * scale, c.nms_lead, c.nms_lead_radius * scale)

    def mode_probs(self, scores: np.ndarray, goals: np.ndarray, picks: np.ndarray) -> np.ndarray:
        """Mixture weights of the selected goals.

        "aggregate" (default): each candidate's softmax probability goes to the nearest selected goal, so a mode's
        weight is the goal mass it stands for (NMS suppressed its neighbours; their mass is not lost).
        "selected": the softmax over the selected goals' own scores.
        """
        if self.config.mode_probs == "selected":
            logit = scores[picks]
            p = np.exp(logit - logit.max())
            return p / p.sum()
        valid = np.isfinite(scores)
        p = np.exp(scores[valid] - scores[valid].max())
        p /= p.sum()
        d = ((goals[valid][:, None] - goals[picks][None]) ** 2).sum(-1)
        mass = np.bincount(np.argmin(d, axis=1), weights=p, minlength=len(picks))
        return mass / mass.sum()

    @staticmethod
    def mask_offroad_goals(
        scores: np.ndarray,
        goals: np.ndarray,
        n_lane_goals: int,
        origin: np.ndarray,
        heading: float,
        side: RoadSide,
        num: int,
    ) -> None:
        """Set to -inf (in place) the scores [G] of the kinematic goals (target frame, `goals[n_lane_goals:]`) that
        lie beyond a road edge, unless the target (at `origin`, facing `heading`) starts off the road, say in a parking
        lot, or fewer than `num` candidates would remain.

        Without it, about half of the 32 selected goals are kinematic endpoints and 65 % of those lie off the road
        (WOMD test opponents), which the adversaries then turn into plans that cross curbs."""
        if side.beyond_edge(np.asarray(origin, np.float64)[None])[0]:
            return
        kin = slice(n_lane_goals, None)
        alive = np.isfinite(scores[kin])
        off = alive & side.beyond_edge(to_scene(goals[kin], origin, heading))
        if np.isfinite(scores).sum() - off.sum() >= num:
            scores[kin][off] = -np.inf

    @staticmethod
    def route(request: Request, local: np.ndarray, origin: np.ndarray, heading: float) -> np.ndarray:
        """Modes [M, 80, 2] (target frame) with the ones that come too close to a road edge re-laid along the lane
        graph (`catbench.prior.routing`; each map's graph and edge samples are built once and cached)."""
        s = request.scenario
        graph, edges = scene_lanes(s.road_map)
        scene_xy = to_scene(local, origin, heading)
        width = float(s.width[request.agent])
        routed_xy, routed = route_modes(graph, edges, origin, heading, scene_xy, width, RoutingConfig())
        return np.where(routed[:, None, None], to_local(routed_xy, origin, heading), local)

    def chunks(self, road_map: RoadMap) -> MapChunks:
        """The map resampled at this prior's spacing (`map_chunks`), built once per map object."""
        c = self.config
        build = functools.partial(map_chunks, road_map, c)
        return per_map(road_map, ("chunks", c.point_spacing, c.chunk_points), build)

    def forecast_batch(self, requests: list[Request], num_modes: int | None = None) -> list[Forecast]:
        """Forecasts for many requests in one network call; each scene's map is resampled once per call."""
        if not requests:
            return []
        m = num_modes or self.config.num_modes
        records = [
            target_features(
                r.scenario, r.agent, self.chunks(r.scenario.road_map), self.config, r.influencer, r.influencer_future
            )
            for r in requests
        ]
        batch = stack(records)
        inputs = batch_to_torch(batch)
        with torch.inference_mode():
            ctx, lane_tok = self.net.encode(inputs)
            scores, offsets, xy, _ = self.net.goals(ctx, lane_tok, inputs)
            refined = (xy + offsets).numpy().astype(np.float64)
            scores_np = scores.numpy().astype(np.float64)
            if self.config.onroad_goals:
                n_lane_goals = batch["lane"].shape[1] * batch["lane"].shape[2]
                for i, r in enumerate(requests):
                    origin, heading = batch["origin"][i], float(batch["heading"][i])
                    side = per_map(r.scenario.road_map, "road_side", functools.partial(_road_side, r.scenario.road_map))
                    self.mask_offroad_goals(scores_np[i], refined[i], n_lane_goals, origin, heading, side, m)
            picks = np.stack(
                [self.select(scores_np[i], refined[i], m, float(batch["speed"][i])) for i in range(len(records))]
            )
            rows = np.arange(len(records))[:, None]
            goals = refined[rows, picks]
            mean, scale = self.net.decode(ctx, torch.from_numpy(goals).float())
            mean_np, scale_np = mean.numpy().astype(np.float64), scale.numpy().astype(np.float64)
        out = []
        for i, r in enumerate(requests):
            probs = self.mode_probs(scores_np[i], refined[i], picks[i])
            order = np.argsort(-probs, kind="stable")
            probs = probs[order]
            origin, heading = batch["origin"][i], float(batch["heading"][i])
            local = mean_np[i, order]
            if self.config.lane_routing and r.scenario.agent_type[r.agent] == AgentType.VEHICLE:
                local = self.route(r, local, origin, heading)
            scene_xy = to_scene(local, origin, heading)
            yaw = moving_average_yaw(scene_xy, origin, heading)
            out.append(
                Forecast(
                    trajectories=np.concatenate([scene_xy, yaw[..., None]], axis=-1),
                    probs=probs,
                    mean_local=local,
                    scale=scale_np[i, order],
                    goals_local=goals[i, order],
                    origin=origin,
                    heading=heading,
                )
            )
        return out

    def predict(self, scenario: Scenario, agent_index: int, num_modes: int = 32) -> tuple[np.ndarray, np.ndarray]:
        """(trajectories [M, 80, 3] x, y, yaw in the scenario's frame, probs [M]) of one agent's frames 11..90."""
        f = self.forecast_batch([Request(scenario, agent_index)], num_modes)[0]
        return f.trajectories, f.probs

    def predict_batch(
        self, requests: list[Request | tuple[Scenario, int]], num_modes: int = 32
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """`predict` for many (scenario, agent) pairs or `Request`s in one network call."""
        reqs = [r if isinstance(r, Request) else Request(*r) for r in requests]
        return [(f.trajectories, f.probs) for f in self.forecast_batch(reqs, num_modes)]

    def predict_conditional(
        self,
        scenario: Scenario,
        agent_index: int,
        influencer: int,
        influencer_future: np.ndarray | None = None,
        num_modes: int = 32,
    ) -> tuple[np.ndarray, np.ndarray]:
        """The agent's modes given the influencer's future ([80, 2] scene frame; None = its logged future)."""
        f = self.forecast_batch([Request(scenario, agent_index, influencer, influencer_future)], num_modes)[0]
        return f.trajectories, f.probs

    def log_likelihood(
        self,
        scenario: Scenario,
        agent_index: int,
        trajectory: np.ndarray,
        mask: np.ndarray | None = None,
        influencer: int | None = None,
        influencer_future: np.ndarray | None = None,
        num_modes: int = 32,
    ) -> float:
        """Log density (nats) of the agent's frames 11..90 `trajectory` [80, >=2] under its M-mode mixture."""
        f = self.forecast_batch([Request(scenario, agent_index, influencer, influencer_future)], num_modes)[0]
        return f.log_likelihood(trajectory, mask)


def _road_side(road_map: RoadMap) -> RoadSide:
    return RoadSide(road_map.edge_segments())


def default_weights_path() -> Path:
    """`$CATBENCH_PRIOR_WEIGHTS`, else `assets/prior/prior.pt` beside the `catbench` package (a checkout)."""
    env = os.environ.get(WEIGHTS_ENV_VAR)
    if env:
        return Path(env)
    return Path(__file__).resolve().parents[2] / "assets" / "prior" / "prior.pt"


@functools.lru_cache(maxsize=1)
def _load_cached(path: str, mtime_ns: int) -> TrafficPrior:
    return TrafficPrior.load(path)


def load_default_prior() -> TrafficPrior:
    """The shipped prior (loaded once per process and weights file); needs no WOMD data."""
    path = default_weights_path()
    if not path.exists():
        raise FileNotFoundError(
            f"{path}: traffic-prior weights not found; set ${WEIGHTS_ENV_VAR} or run `python -m catbench prior train`"
        )
    return _load_cached(str(path), path.stat().st_mtime_ns)


__all__ = ["Forecast", "Request", "TrafficPrior", "default_weights_path", "load_default_prior"]

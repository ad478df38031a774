"""Configuration of the traffic prior: the feature window, the network size and the goal selection.

One frozen dataclass, stored beside the weights, so a checkpoint always rebuilds the network and the features it
was trained with (`PriorConfig.from_dict(PriorConfig().to_dict())` round-trips).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass


@dataclass(frozen=True)
class PriorConfig:
    """Everything that shapes the prior's features, network and outputs.

    Attributes:
      hidden: width of every embedding (D).
      heads, layers: attention heads and transformer layers of the scene fusion.
      decoder_hidden: width of the trajectory decoder's MLP.
      max_lane_chunks, max_edge_chunks: lane-centreline and road-edge polyline chunks kept per target (L, E).
      chunk_points: points per chunk (P); every chunk spans `(chunk_points - 1) * point_spacing` metres.
      point_spacing: resampling step along map polylines (m); it is also the spacing of the lane goal candidates.
      map_radius: base radius of the map window (m); it grows with speed so a fast car sees where it can get to.
      max_neighbours, neighbour_radius: nearest other agents valid at the current frame, within this radius (m).
      influencer_stride: frames between the influencer-future samples given to the conditional input.
      kin_speed_factors: speed multipliers of the kinematic goal candidates (constant speed, constant yaw rate).
      kin_abs_speeds: extra absolute speeds (m/s), so a stopped car still has distinct moving candidates.
      kin_yaw_rates: yaw rates (rad/s) of the kinematic candidates; +-0.4 rad/s over 8 s is a U-turn.
      nms_radius: base distance (m) between two selected goals; scaled by `1 + speed / nms_speed_scale`.
      nms_speed_scale: speed (m/s) at which the NMS radius doubles.
      nms_lead, nms_lead_radius: the first `nms_lead` goals are kept `nms_lead_radius` apart instead (same speed
        scaling), so that the few most probable modes spread out; 0 disables it.
      mode_probs: "aggregate" (a mode's probability is the softmax mass of the candidates nearest to its goal) or
        "selected" (softmax over the selected goals' scores); see `TrafficPrior.mode_probs`.
      num_modes: default number of modes M.
      onroad_goals: at inference, drop kinematic goal candidates beyond a road edge (`metrics.beyond_edge`) for a
        target that starts on the road, as long as M candidates remain; lane goals are on the road already.
        Selection only: training never sees it, so it can be switched on weights trained without it.
      lane_routing: at inference, re-lay a vehicle's modes that come too close to a road edge along the lane graph,
        keeping their end points and arc-length profiles (`catbench.prior.routing`); inference only, like
        `onroad_goals`.
    """

    hidden: int = 64
    heads: int = 4
    layers: int = 2
    decoder_hidden: int = 128
    max_lane_chunks: int = 128
    max_edge_chunks: int = 32
    chunk_points: int = 10
    point_spacing: float = 2.0
    map_radius: float = 60.0
    max_neighbours: int = 32
    neighbour_radius: float = 60.0
    influencer_stride: int = 5
    kin_speed_factors: tuple[float, ...] = (0.25, 0.5, 0.75, 1.0, 1.25, 1.5)
    kin_abs_speeds: tuple[float, ...] = (1.5, 4.0, 8.0, 13.0)
    kin_yaw_rates: tuple[float, ...] = (0.0, -0.05, 0.05, -0.12, 0.12, -0.2, 0.2, -0.3, 0.3, -0.4, 0.4)
    nms_radius: float = 6.0
    nms_speed_scale: float = 10.0
    nms_lead: int = 6
    nms_lead_radius: float = 8.0
    mode_probs: str = "aggregate"
    num_modes: int = 32
    onroad_goals: bool = True
    lane_routing: bool = True

    @property
    def n_kin(self) -> int:
        """Kinematic goal candidates: one per (speed, yaw rate) pair plus the stopping point."""
        return (len(self.kin_speed_factors) + len(self.kin_abs_speeds)) * len(self.kin_yaw_rates) + 1

    @property
    def n_goals(self) -> int:
        """Goal candidates per target (G): every lane-chunk point plus the kinematic ones."""
        return self.max_lane_chunks * self.chunk_points + self.n_kin

    def to_dict(self) -> dict[str, object]:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, record: dict[str, object]) -> PriorConfig:
        names = {f.name for f in dataclasses.fields(cls)}
        unknown = set(record) - names
        if unknown:
            raise ValueError(f"prior config: unknown fields {sorted(unknown)}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in record.items()})  # type: ignore[arg-type]


@dataclass(frozen=True)
class TrainConfig:
    """Training schedule of `prior train` (the defaults are the shipped model's).

    Attributes:
      epochs: passes over the train targets.
      batch_size: targets per step.
      lr, weight_decay: AdamW; the learning rate decays on a cosine to `lr * final_lr_fraction`.
      rotation: half-width (rad) of the uniform random rotation applied to each target's frame.
      conditional_fraction: chance that a target with an interacting partner sees the partner's true future.
      goal_sigma: width (m) of the soft goal-classification target around the true endpoint.
      goal_noise: std (m) of the noise on the true endpoint given to the decoder (teacher forcing), so the
        decoder and its scales learn to complete from an imperfect goal.
      interact_distance: two agents interact when their future paths come within this distance (m).
      static_weight: loss weight of targets that move less than 1 m over the future.
      threads: torch threads (part of what makes a run reproducible).
    """

    epochs: int = 24
    batch_size: int = 64
    lr: float = 2e-3
    weight_decay: float = 1e-4
    final_lr_fraction: float = 0.02
    rotation: float = 0.4
    conditional_fraction: float = 0.5
    goal_sigma: float = 1.5
    goal_noise: float = 0.75
    interact_distance: float = 3.0
    static_weight: float = 0.3
    threads: int = 1

    def to_dict(self) -> dict[str, object]:
        return dataclasses.asdict(self)


def default_config() -> PriorConfig:
    return PriorConfig()


def default_train_config() -> TrainConfig:
    return TrainConfig()

"""The traffic override types, defined in `catbench.scenario.traffic` (below the simulator) and named here for the
env's callers."""

from catbench.scenario.traffic import AgentFuture, TrafficOverride, apply_traffic

__all__ = ["AgentFuture", "TrafficOverride", "apply_traffic"]

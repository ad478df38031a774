"""Stage 1: scenario datatypes, importers and the bank."""

from catbench.scenario.bank import Bank, BankEntry, BankReport, write_bank
from catbench.scenario.types import (
    AgentType,
    LaneState,
    MapFeatureType,
    RoadMap,
    Scenario,
    ScenarioError,
    TrafficLights,
    wrap_angle,
)

__all__ = [
    "AgentType",
    "Bank",
    "BankEntry",
    "BankReport",
    "LaneState",
    "MapFeatureType",
    "RoadMap",
    "Scenario",
    "ScenarioError",
    "TrafficLights",
    "wrap_angle",
    "write_bank",
]

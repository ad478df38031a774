"""Stage 6: driving agents (replay, IDM, RL), by name through `get_agent`."""

from catbench.agents.base import Agent, drive_env
from catbench.agents.registry import agent_names, get_agent, register_agent

__all__ = ["Agent", "agent_names", "drive_env", "get_agent", "register_agent"]

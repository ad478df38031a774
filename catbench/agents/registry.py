"""Agents by name: `catbench.registry` entries whose factories resolve lazily (module path strings), so that
looking up "replay" never imports a learned agent's dependencies (torch, for "pretrained"); other stages add
names with `register_agent`, declaring the weight files an agent loads by default (digested by `bench
generation`) and its column label."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import Any

from catbench.agents.base import Agent
from catbench.registry import Entry, Ref, Registry

AgentFactory = Callable[..., Agent]

AGENTS: Registry[Entry] = Registry("agent")
"""Entries by agent name; add with `register_agent`."""


def register_agent(
    name: str, factory: str | AgentFactory, replace: bool = False, *, label: str = "",
    weights: Mapping[str, Ref] | None = None,
) -> None:  # fmt: skip
    """Add an agent under `name`: a factory `(**kwargs) -> Agent` or a "module:attribute" path to one."""
    AGENTS.register(Entry(name, factory, label, weights=dict(weights or {})), replace=replace)


def unregister_agent(name: str) -> None:
    """Remove an agent (a plug-in's or a test's registration)."""
    AGENTS.unregister(name)


def agent_names() -> list[str]:
    return sorted(AGENTS)


def agent_label(name: str) -> str:
    """The agent's column label in tables (its name when it has none or is not registered)."""
    return AGENTS[name].title if name in AGENTS else name


def get_agent(name: str, **kwargs: Any) -> Agent:
    """A new agent of the registered `name`, built with `kwargs`."""
    return AGENTS.entry(name).build(**kwargs)


register_agent("replay", "catbench.agents.replay:ReplayAgent", label="Replay")
register_agent("idm", "catbench.agents.idm:IDMAgent", label="IDM")
register_agent("pretrained", "catbench.agents.rl:PretrainedAgent", label="Pretrained",
               weights={"pretrained": "catbench.agents.rl:pretrained_path"})  # fmt: skip
register_agent("closed_loop", "catbench.agents.rl:ClosedLoopAgent")

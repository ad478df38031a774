"""Agents by name. Built-in names resolve lazily (module path strings), so that looking up "replay" never imports
a learned agent's dependencies (torch, for "pretrained"); other stages add names with `register_agent`."""

from __future__ import annotations

import importlib
from collections.abc import Callable
from typing import Any

from catbench.agents.base import Agent

AgentFactory = Callable[..., Agent]

_REGISTRY: dict[str, str | AgentFactory] = {
    "replay": "catbench.agents.replay:ReplayAgent",
    "idm": "catbench.agents.idm:IDMAgent",
    "pretrained": "catbench.agents.rl:PretrainedAgent",
    "closed_loop": "catbench.agents.rl:ClosedLoopAgent",
}


def register_agent(name: str, factory: str | AgentFactory, replace: bool = False) -> None:
    """Add an agent under `name`: a factory `(**kwargs) -> Agent` or a "module:attribute" path to one."""
    if name in _REGISTRY and not replace:
        raise ValueError(f"agent {name!r} is already registered")
    _REGISTRY[name] = factory


def agent_names() -> list[str]:
    return sorted(_REGISTRY)


def get_agent(name: str, **kwargs: Any) -> Agent:
    """A new agent of the registered `name`, built with `kwargs`."""
    try:
        factory = _REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown agent {name!r}; known: {', '.join(agent_names())}") from None
    if isinstance(factory, str):
        module, _, attr = factory.partition(":")
        factory = getattr(importlib.import_module(module), attr)
    return factory(**kwargs)

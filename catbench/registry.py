"""Named, lazily built parts — generators, agents, training pipelines — in one registry type.

An `Entry` names its factory as a callable or as a "module:attribute" string resolved at first use, so listing
the names never imports a part's dependencies (torch for a learned agent). It carries its table label, its
default options and the weight files it loads by default (each a "module:attribute" of a function returning the
path, or such a function), which `bench generation` digests into its manifest: a new part declares them where it
is registered, and no other list needs to know.

Plug-ins are installed code: a registry first looked at imports every module its entry-point group names
(`catbench.generators`, `catbench.agents`, `catbench.pipelines`, declared in the plug-in's package metadata), and
each module registers its parts on import. Every process does so on its own, so spawned workers see the same
parts as the command that started them, and nothing a data file says is ever imported. See docs/extending.md,
"Registering a generator, agent or pipeline".
"""

from __future__ import annotations

import importlib
import importlib.metadata
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Generic, TypeVar

Ref = str | Callable[..., Any]
"""A callable, or the "module:attribute" path of one."""


def resolve(ref: Ref) -> Callable[..., Any]:
    """The callable `ref` names (importing its module on first use)."""
    if isinstance(ref, str):
        module, _, attr = ref.partition(":")
        return getattr(importlib.import_module(module), attr)
    return ref


@dataclass(frozen=True)
class Entry:
    """A registered part.

    Attributes:
      name: the registry name (what `--agents`, `--methods`, `--pipelines` take).
      factory: builds the part from keyword options (a callable or "module:attribute").
      label: the part's row / column label in tables (default: the name).
      options: default keyword options of the factory.
      weights: weight files the part loads by default, {digest name: function returning the path (or its
        "module:attribute")}.
      description: one line for `--help`.
    """

    name: str
    factory: Ref
    label: str = ""
    options: Mapping[str, Any] = field(default_factory=dict)
    weights: Mapping[str, Ref] = field(default_factory=dict)
    description: str = ""

    @property
    def title(self) -> str:
        """The label, else the name."""
        return self.label or self.name

    def load(self) -> Callable[..., Any]:
        return resolve(self.factory)

    def build(self, **options: Any) -> Any:
        """The part, built with the default options updated by `options`."""
        return self.load()(**{**self.options, **options})

    def weight_files(self) -> dict[str, Path]:
        """{digest name: path} of the declared weight files."""
        return {key: Path(resolve(ref)()) for key, ref in self.weights.items()}


E = TypeVar("E", bound=Entry)


class PluginError(ValueError):
    """An installed plug-in that cannot be imported (the message names its entry point)."""


def entry_point_group(kind: str) -> str:
    """The entry-point group of a registry's plug-ins: "generator" -> "catbench.generators"."""
    return f"catbench.{kind}s"


class Registry(Mapping[str, E], Generic[E]):
    """Entries by name, in registration order; `kind` names them in errors ("agent", "generator", "pipeline").

    Looking at the entries (a lookup, `in`, iteration) first imports the plug-ins of `entry_point_group(kind)`;
    `register` does not, so the built-in parts register while their own modules are still being imported."""

    def __init__(self, kind: str):
        self.kind = kind
        self.group = entry_point_group(kind)
        self._entries: dict[str, E] = {}
        self._plugins_loaded = False

    def load_plugins(self) -> None:
        """Import each module of the entry-point group once per process (each registers its parts)."""
        if self._plugins_loaded:
            return
        self._plugins_loaded = True  # first: a plug-in's own registration looks at the registry
        for point in sorted(importlib.metadata.entry_points(group=self.group), key=lambda p: p.name):
            try:
                point.load()
            except Exception as err:  # any failure of installed code: one line naming it, not its traceback
                raise PluginError(f"{self.kind} plug-in {point.name!r} (entry point {point.value!r} in group "
                                  f"{self.group!r}) cannot be loaded: {type(err).__name__}: {err}") from None

    def registered(self) -> Mapping[str, E]:
        """The entries registered so far, plug-ins not loaded (what a registration checks itself against)."""
        return self._entries

    def register(self, entry: E, replace: bool = False) -> E:
        if entry.name in self._entries and not replace:
            raise ValueError(f"{self.kind} {entry.name!r} is already registered")
        self._entries[entry.name] = entry
        return entry

    def unregister(self, name: str) -> None:
        if self._entries.pop(name, None) is None:
            raise ValueError(f"{self.kind} {name!r} is not registered")

    def entry(self, name: str) -> E:
        """The entry of `name`; an unknown name raises `ValueError` listing the known ones."""
        self.load_plugins()
        try:
            return self._entries[name]
        except KeyError:
            raise ValueError(f"unknown {self.kind} {name!r}; known: {', '.join(sorted(self._entries))}") from None

    def __getitem__(self, name: str) -> E:
        self.load_plugins()
        return self._entries[name]

    def __contains__(self, name: object) -> bool:
        self.load_plugins()
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        self.load_plugins()
        return iter(self._entries)

    def __len__(self) -> int:
        self.load_plugins()
        return len(self._entries)


__all__ = ["Entry", "PluginError", "Ref", "Registry", "entry_point_group", "resolve"]

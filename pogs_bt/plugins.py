"""One registry of node types for built-ins and plugins alike.

A node class declares itself once (name, category, a pydantic ``Params`` model,
blackboard keys read/written, a one-line summary); that declaration drives mission
validation, the JSON Schema, ``pogs-bt plugins`` and the generated docs.

Plugins are found two ways, and never through a mission file:
* installed packages advertising the entry-point group ``pogs_bt.behaviors``
  (the value is a module to import, or a ``register(registry)`` callable);
* modules a person names on the command line (``--plugin MODULE``).
A mission's ``plugins:`` list only says which of these it needs; it imports nothing.
"""

from __future__ import annotations

import importlib
import importlib.metadata
import logging
from dataclasses import dataclass, field
from typing import Any, Literal

from pydantic import BaseModel

from pogs_bt.belief import BeliefUse
from pogs_bt.errors import PogsError

log = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "pogs_bt.behaviors"
Category = Literal["composite", "decorator", "action", "condition"]


@dataclass(frozen=True)
class NodeType:
    """The single declaration of a node type."""

    name: str
    category: Category
    cls: type
    params: type[BaseModel]
    summary: str
    reads: tuple[str, ...] = ()
    writes: tuple[str, ...] = ()
    belief: BeliefUse = field(default_factory=BeliefUse)  # the Belief fields it reads, writes
    services: tuple[str, ...] = ()  # the world's services it needs (robot, cameras ...)
    origin: str = "builtin"
    aliases: tuple[str, ...] = ()

    @property
    def takes_children(self) -> bool:
        return self.category == "composite"

    @property
    def takes_child(self) -> bool:
        return self.category == "decorator"


@dataclass
class Registry:
    types: dict[str, NodeType] = field(default_factory=dict)
    aliases: dict[str, str] = field(default_factory=dict)
    _loaded_builtins: bool = False
    _loaded_entry_points: bool = False

    def register(self, cls: type, origin: str | None = None) -> type:
        """Register a node class from its declared attributes; idempotent per class."""
        name = getattr(cls, "type_name", None)
        if not name or not isinstance(name, str):
            raise PogsError(f"{cls.__qualname__} has no 'type_name' to register under")
        params = getattr(cls, "Params", None)
        if params is None or not (isinstance(params, type) and issubclass(params, BaseModel)):
            raise PogsError(f"{cls.__qualname__}.Params must be a pydantic model")
        summary = (
            getattr(cls, "summary", "") or (cls.__doc__ or "").strip().split("\n")[0]
        ).strip()
        node_type = NodeType(
            name=name,
            category=getattr(cls, "category", "action"),
            cls=cls,
            params=params,
            summary=summary,
            reads=tuple(getattr(cls, "reads", ())),
            writes=tuple(getattr(cls, "writes", ())),
            belief=_belief_use(cls),
            services=tuple(getattr(cls, "services", ())),
            origin=origin or cls.__module__,
            aliases=tuple(getattr(cls, "aliases", ())),
        )
        existing = self.types.get(name)
        # the same class from a module imported again (a reload) replaces the old one
        reloaded = existing is not None and (existing.cls.__qualname__, existing.origin) == (
            cls.__qualname__,
            node_type.origin,
        )
        if existing is not None and existing.cls is not cls and not reloaded:
            raise PogsError(
                f"node type '{name}' is registered twice: by {existing.origin}."
                f"{existing.cls.__qualname__} and by {node_type.origin}.{cls.__qualname__}"
            )
        self.types[name] = node_type
        for alias in node_type.aliases:
            self.aliases[alias] = name
        return cls

    def resolve_name(self, name: str) -> str | None:
        self.ensure_loaded()
        if name in self.types:
            return name
        return self.aliases.get(name)

    def get(self, name: str) -> NodeType:
        real = self.resolve_name(name)
        if real is None:
            raise KeyError(name)
        return self.types[real]

    def names(self, with_aliases: bool = True) -> list[str]:
        self.ensure_loaded()
        names = set(self.types)
        if with_aliases:
            names |= set(self.aliases)
        return sorted(names)

    def ensure_loaded(self) -> None:
        if not self._loaded_builtins:
            self._loaded_builtins = True
            importlib.import_module("pogs_bt.behaviors")
        if not self._loaded_entry_points:
            self._loaded_entry_points = True
            self.load_entry_points()

    def load_entry_points(self) -> list[str]:
        """Load every installed plugin; returns their names. A broken plugin is a clear error."""
        loaded = []
        for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
            try:
                target = ep.load()
            except Exception as exc:
                raise PogsError(
                    f"plugin entry point '{ep.name} = {ep.value}' (group {ENTRY_POINT_GROUP}) "
                    f"failed to import: {type(exc).__name__}: {exc}"
                ) from exc
            if callable(target) and not isinstance(target, type):
                target(self)
            loaded.append(ep.name)
            log.debug("loaded plugin entry point %s", ep.name)
        return loaded

    def load_modules(self, modules: list[str]) -> None:
        """Import modules a person allowed on the command line (``--plugin``); a mission
        never imports anything (its ``plugins:`` are checked by
        :meth:`installed_plugins`)."""
        self.ensure_loaded()
        for module in modules:
            importlib.import_module(module)

    def installed_plugins(self) -> set[str]:
        """What a mission's ``plugins:`` may name: each installed entry point of the group
        ``pogs_bt.behaviors`` by its name and by its module (read from package metadata,
        nothing imported)."""
        names: set[str] = set()
        for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
            names.add(ep.name)
            names.add(ep.value.split(":", 1)[0].strip())
        return names

    def rescan_entry_points(self) -> list[str]:
        self._loaded_entry_points = True
        return self.load_entry_points()


REGISTRY = Registry()


def behavior(cls: type) -> type:
    """Class decorator: register a node type in the global registry."""
    return REGISTRY.register(cls)


def describe(node_type: NodeType) -> dict[str, Any]:
    """A machine-readable description of a node type (palette, docs, ``plugins --json``)."""
    from pogs_bt.behaviors.base import param_infos

    return {
        "name": node_type.name,
        "category": node_type.category,
        "summary": node_type.summary,
        "origin": node_type.origin,
        "aliases": list(node_type.aliases),
        "params": [p.__dict__ for p in param_infos(node_type.params)],
        "reads": list(node_type.reads),
        "writes": list(node_type.writes),
        "belief": {
            "reads": list(node_type.belief.reads),
            "writes": list(node_type.belief.writes),
            "needs": list(node_type.belief.needs),
        },
        "services": list(node_type.services),
    }


def _belief_use(cls: type) -> BeliefUse:
    use = getattr(cls, "belief", None)
    if use is None:
        return BeliefUse()
    if not isinstance(use, BeliefUse):
        raise PogsError(f"{cls.__qualname__}.belief must be a pogs_bt.belief.BeliefUse")
    return use

"""The shared POGS blackboard: scoped keys on top of py_trees' storage.

py_trees keeps one process-wide key/value store. We add what missions need:
* scopes: every subtree include gets its own namespace (``/pick/target``) unless
  the include remaps a key to a key of its parent (BT.CPP-style ports);
* well-known keys that subsystems publish (the object registry, tracked poses),
  declared once with a type and description so missions can be checked against
  them before the first tick.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import py_trees
from pydantic import TypeAdapter, ValidationError

SEPARATOR = "/"


@dataclass
class Scope:
    """A blackboard namespace; ``remaps`` maps local key -> absolute key."""

    namespace: str = ""
    remaps: dict[str, str] = field(default_factory=dict)

    def resolve(self, key: str) -> str:
        """Absolute storage name for ``key`` seen from this scope.

        ``/x`` is absolute; ``x`` lives in this scope's namespace unless remapped.
        Dotted access (``target.id``) keeps the suffix: only the head is scoped.
        """
        key = key.strip()
        if key.startswith(SEPARATOR):
            return key
        head, dot, rest = key.partition(".")
        if head in self.remaps:
            return self.remaps[head] + (dot + rest if dot else "")
        return f"{self.namespace}{SEPARATOR}{key}"

    def child(self, name: str, remaps: dict[str, str]) -> Scope:
        return Scope(namespace=f"{self.namespace}{SEPARATOR}{name}", remaps=dict(remaps))


ROOT_SCOPE = Scope()


def storage_key(absolute: str) -> str:
    """The py_trees storage key for an absolute name (drops any dotted attribute suffix)."""
    return absolute.partition(".")[0]


@dataclass(frozen=True)
class WellKnownKey:
    """A key a subsystem publishes, with its type (checked on write) and meaning."""

    name: str
    type: Any
    description: str
    prefix: bool = False  # True: the name is a namespace, e.g. /tracking/<object>


_WELL_KNOWN: dict[str, WellKnownKey] = {}


def declare_key(name: str, type_: Any, description: str, prefix: bool = False) -> WellKnownKey:
    """Declare a key that a service or behaviour family publishes (absolute name)."""
    if not name.startswith(SEPARATOR):
        name = SEPARATOR + name
    key = WellKnownKey(name, type_, description, prefix)
    _WELL_KNOWN[name] = key
    return key


def is_well_known(absolute: str) -> bool:
    head = storage_key(absolute)
    if head in _WELL_KNOWN:
        return True
    return any(k.prefix and head.startswith(k.name + SEPARATOR) for k in _WELL_KNOWN.values())


class BlackboardTypeError(TypeError):
    pass


def check_type(absolute: str, value: Any) -> Any:
    """Validate a write to a well-known key; other keys take any value."""
    decl = _WELL_KNOWN.get(storage_key(absolute))
    if decl is None or decl.type is Any:
        return value
    try:
        return TypeAdapter(decl.type).validate_python(value)
    except ValidationError as exc:
        raise BlackboardTypeError(
            f"blackboard key {absolute} expects {decl.type!r}: {exc.errors()[0]['msg']}"
        ) from None


def reset() -> None:
    """Wipe every key and client: each run starts from a clean blackboard."""
    py_trees.blackboard.Blackboard.clear()


def write(absolute: str, value: Any) -> None:
    """Write a value from outside any behaviour (mission defaults, services)."""
    py_trees.blackboard.Blackboard.set(storage_key(absolute), check_type(absolute, value))


def read(absolute: str, default: Any = None) -> Any:
    try:
        return py_trees.blackboard.Blackboard.get(absolute)
    except KeyError:
        return default


def exists(absolute: str) -> bool:
    return py_trees.blackboard.Blackboard.exists(storage_key(absolute))

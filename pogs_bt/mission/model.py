"""The validated form of a mission: a tree of :class:`NodeDef` plus settings."""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from pogs_bt.blackboard import Scope
from pogs_bt.errors import Loc


@dataclass
class NodeDef:
    """One node of a mission tree, as validated (before any py_trees object exists)."""

    type: str
    name: str
    path: str
    category: str
    loc: Loc
    scope: Scope
    values: dict[str, Any] = field(default_factory=dict)  # literal | Ref | Template
    keys: dict[str, str] = field(default_factory=dict)  # output/key params -> absolute key
    fixed_keys: dict[str, str] = field(default_factory=dict)  # declared reads/writes -> absolute
    display: dict[str, Any] = field(default_factory=dict)  # params as written, for pictures
    children: list[NodeDef] = field(default_factory=list)
    source: str = ""  # subtree file, for includes

    def walk(self):
        yield self
        for child in self.children:
            yield from child.walk()

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {
            "type": self.type,
            "name": self.name,
            "path": self.path,
            "category": self.category,
            "params": _jsonable(self.display),
        }
        if self.source:
            out["source"] = self.source
        if self.children:
            out["children"] = [c.to_json() for c in self.children]
        return out


@dataclass
class ViewNode:
    """A node as pictures need it; built from a NodeDef or from a run's ``tree.json``."""

    type: str
    name: str
    path: str
    category: str
    params: dict[str, Any]
    children: list[ViewNode] = field(default_factory=list)

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> ViewNode:
        return cls(
            type=data["type"],
            name=data["name"],
            path=data["path"],
            category=data["category"],
            params=data.get("params", {}),
            children=[cls.from_json(c) for c in data.get("children", [])],
        )

    @classmethod
    def from_def(cls, node: NodeDef) -> ViewNode:
        return cls.from_json(node.to_json())

    def walk(self):
        yield self
        for child in self.children:
            yield from child.walk()


def _jsonable(value: Any) -> Any:
    """Plain JSON data: NaN and infinities become null (strict JSON has neither)."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, str | int | float | bool) or value is None:
        return value
    return str(value)


@dataclass
class Mission:
    """A loaded, validated mission, ready to build."""

    name: str
    description: str
    file: Path
    params: dict[str, Any]
    blackboard: dict[str, Any]
    plugins: list[str]
    settings: dict[str, Any]  # section name -> validated pydantic model
    root: NodeDef
    resolved: dict[str, Any]  # the mission after includes, ${params} and --set, as plain data
    plugin_modules: tuple[str, ...] = ()  # modules the person running it allowed (--plugin)
    trust_paths: bool = False  # --trust-paths: reads not contained to the mission's folders

    def section(self, name: str) -> Any:
        return self.settings.get(name)

    @property
    def slug(self) -> str:
        """The name as it appears in file names: letters, digits, '.', '_' and '-', at
        most 64 characters (a name of '../../x' or with a NUL names no other folder)."""
        text = re.sub(r"[^A-Za-z0-9._-]+", "-", self.name).strip(".-")[:64].strip(".-")
        return text or "mission"

"""Validated mission -> py_trees tree, one registered node class per node."""

from __future__ import annotations

import py_trees

from pogs_bt.behaviors.base import BuiltNode
from pogs_bt.mission.model import Mission, NodeDef
from pogs_bt.plugins import REGISTRY, Registry


def build_node(node: NodeDef, registry: Registry = REGISTRY) -> py_trees.behaviour.Behaviour:
    children = [build_node(child, registry) for child in node.children]
    node_type = registry.get(node.type)
    values = dict(node.values)
    if node.type == "subtree":
        values = {}
    built = node_type.cls.build(
        node.name,
        BuiltNode(
            path=node.path,
            scope=node.scope,
            values=values,
            keys=dict(node.keys),
            fixed_keys=dict(node.fixed_keys),
        ),
        children,
    )
    built.pogs_path = node.path  # type: ignore[attr-defined]
    built.pogs_type = node.type  # type: ignore[attr-defined]
    return built


def build(mission: Mission, registry: Registry = REGISTRY) -> py_trees.behaviour.Behaviour:
    """The root behaviour of the mission's tree (not yet set up)."""
    return build_node(mission.root, registry)

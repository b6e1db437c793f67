"""Shared vocabulary of the pictures: labels, shapes and status colours."""

from __future__ import annotations

from typing import Any

from pogs_bt.mission.model import ViewNode

STATUS_COLOURS = {
    "SUCCESS": "#2e9d4f",
    "FAILURE": "#d0392b",
    "RUNNING": "#e6a000",
    "INVALID": "#9a9a9a",
}
STATUS_MARK_UNICODE = {"SUCCESS": "✓", "FAILURE": "✕", "RUNNING": "*", "INVALID": "-"}
STATUS_MARK_ASCII = {"SUCCESS": "o", "FAILURE": "x", "RUNNING": "*", "INVALID": "-"}
CATEGORY_FILL = {
    "composite": "#dbe9f7",
    "decorator": "#efe3f7",
    "action": "#ffffff",
    "condition": "#fff6d9",
}
TYPE_SYMBOL_UNICODE = {
    "sequence": "→",
    "selector": "?",
    "parallel": "⇉",
    "guard": "⛨",
    "subtree": "▣",
}
TYPE_SYMBOL_ASCII = {
    "sequence": "->",
    "selector": "?",
    "parallel": "||",
    "guard": "G",
    "subtree": "#",
}


def compact_value(value: Any, limit: int = 28) -> str:
    if isinstance(value, str):
        text = value
    elif isinstance(value, dict):
        text = "{" + ", ".join(f"{k}: {compact_value(v, 12)}" for k, v in value.items()) + "}"
    elif isinstance(value, list):
        text = "[" + ", ".join(compact_value(v, 12) for v in value) + "]"
    else:
        text = repr(value)
    return text if len(text) <= limit else text[: limit - 3] + "..."


def params_text(node: ViewNode, limit: int = 3) -> str:
    items = [f"{k}={compact_value(v)}" for k, v in node.params.items()]
    if len(items) > limit:
        items = [*items[:limit], "..."]
    return ", ".join(items)


def label(node: ViewNode) -> str:
    """``name [type]`` or just ``type`` when the name is the type."""
    if node.name == node.type or node.name.startswith(node.type + "_"):
        return node.type if node.name == node.type else f"{node.name}"
    return f"{node.name} [{node.type}]"

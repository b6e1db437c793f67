"""ASCII and Unicode tree drawings, optionally with recorded statuses and feedback."""

from __future__ import annotations

from pogs_bt.mission.model import ViewNode
from pogs_bt.viz.style import (
    STATUS_MARK_ASCII,
    STATUS_MARK_UNICODE,
    TYPE_SYMBOL_ASCII,
    TYPE_SYMBOL_UNICODE,
    label,
    params_text,
)


def _tag(node: ViewNode, unicode: bool) -> str:
    symbols = TYPE_SYMBOL_UNICODE if unicode else TYPE_SYMBOL_ASCII
    if node.type in symbols:
        return symbols[node.type]
    if node.category == "decorator":
        return "◇" if unicode else "<>"
    if node.category == "condition":
        return "¿" if unicode else "c"
    return "•" if unicode else "*"


def render_text(
    root: ViewNode,
    unicode: bool = True,
    statuses: dict[str, str] | None = None,
    feedback: dict[str, str] | None = None,
) -> str:
    marks = STATUS_MARK_UNICODE if unicode else STATUS_MARK_ASCII
    branch, last, pipe, blank = (
        ("├── ", "└── ", "│   ", "    ") if unicode else ("|-- ", "`-- ", "|   ", "    ")
    )
    lines: list[str] = []

    def line_for(node: ViewNode) -> str:
        text = f"[{_tag(node, unicode)}] {label(node)}"
        params = params_text(node)
        if params:
            text += f"  ({params})"
        if statuses is not None:
            status = statuses.get(node.path, "INVALID")
            text = f"{marks.get(status, '-')} {text}"
            note = (feedback or {}).get(node.path, "")
            if note and status != "INVALID":
                text += f"  -- {note}"
        return text

    def walk(node: ViewNode, prefix: str, is_last: bool, is_root: bool) -> None:
        if is_root:
            lines.append(line_for(node))
            child_prefix = ""
        else:
            lines.append(prefix + (last if is_last else branch) + line_for(node))
            child_prefix = prefix + (blank if is_last else pipe)
        for i, child in enumerate(node.children):
            walk(child, child_prefix, i == len(node.children) - 1, False)

    walk(root, "", True, True)
    return "\n".join(lines) + "\n"

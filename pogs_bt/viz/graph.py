"""Graph formats: Graphviz DOT text (and PNG through ``dot``) and Mermaid flowcharts."""

from __future__ import annotations

import shutil
import subprocess

from pogs_bt.errors import PogsError
from pogs_bt.mission.model import ViewNode
from pogs_bt.viz.style import CATEGORY_FILL, STATUS_COLOURS, label, params_text

_DOT_SHAPES = {"composite": "box", "decorator": "hexagon", "action": "box", "condition": "ellipse"}


def _dot_escape(text: str) -> str:
    return text.replace("\\", "\\\\").replace('"', '\\"')


def render_dot(root: ViewNode, statuses: dict[str, str] | None = None) -> str:
    lines = [
        "digraph tree {",
        '  graph [rankdir=TB, fontname="Helvetica", nodesep=0.25, ranksep=0.4];',
        '  node [fontname="Helvetica", fontsize=10, style="filled,rounded"];',
        "  edge [arrowhead=none];",
    ]
    ids: dict[str, str] = {}
    for i, node in enumerate(root.walk()):
        ids[node.path] = f"n{i}"
        params = params_text(node)
        text = _dot_escape(label(node)) + (r"\n" + _dot_escape(params) if params else "")
        attrs = {
            "label": f'"{text}"',
            "shape": _DOT_SHAPES.get(node.category, "box"),
            "fillcolor": f'"{CATEGORY_FILL.get(node.category, "#ffffff")}"',
        }
        if node.category == "composite":
            attrs["style"] = '"filled,bold"'
        if statuses is not None:
            colour = STATUS_COLOURS.get(statuses.get(node.path, "INVALID"), "#9a9a9a")
            attrs["color"] = f'"{colour}"'
            attrs["penwidth"] = "2.5"
        body = ", ".join(f"{k}={v}" for k, v in attrs.items())
        lines.append(f"  {ids[node.path]} [{body}];")
    for node in root.walk():
        for child in node.children:
            lines.append(f"  {ids[node.path]} -> {ids[child.path]};")
    lines.append("}")
    return "\n".join(lines) + "\n"


def render_png(dot_text: str) -> bytes:
    """PNG through Graphviz; says what to install when it is missing."""
    dot = shutil.which("dot")
    if dot is None:
        raise PogsError(
            "PNG output needs the Graphviz 'dot' program, which is not installed "
            "(Debian/Ubuntu: apt-get install graphviz). SVG needs nothing: use --format svg."
        )
    proc = subprocess.run([dot, "-Tpng"], input=dot_text.encode(), capture_output=True, check=False)
    if proc.returncode != 0:
        raise PogsError(f"Graphviz dot failed: {proc.stderr.decode(errors='replace').strip()}")
    return proc.stdout


_MERMAID_SHAPES = {
    "composite": ("{{", "}}"),
    "decorator": ("[/", "/]"),
    "action": ("[", "]"),
    "condition": ("([", "])"),
}


def _mermaid_text(text: str) -> str:
    return text.replace('"', "#quot;")


def render_mermaid(root: ViewNode, statuses: dict[str, str] | None = None) -> str:
    lines = ["flowchart TD"]
    ids: dict[str, str] = {}
    for i, node in enumerate(root.walk()):
        ids[node.path] = f"n{i}"
        params = params_text(node)
        text = _mermaid_text(label(node) + (f"<br/><small>{params}</small>" if params else ""))
        open_, close = _MERMAID_SHAPES.get(node.category, ("[", "]"))
        lines.append(f'  {ids[node.path]}{open_}"{text}"{close}')
    for node in root.walk():
        for child in node.children:
            lines.append(f"  {ids[node.path]} --> {ids[child.path]}")
    for status, colour in STATUS_COLOURS.items():
        lines.append(f"  classDef {status.lower()} stroke:{colour},stroke-width:3px")
    if statuses is not None:
        for node in root.walk():
            status = statuses.get(node.path, "INVALID")
            lines.append(f"  class {ids[node.path]} {status.lower()}")
    return "\n".join(lines) + "\n"

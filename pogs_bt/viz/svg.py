"""SVG tree pictures with our own tidy layout: no Graphviz, no extra packages.

Layout: top-down; each subtree occupies a horizontal band as wide as the sum of
its children's bands (or its own box, if wider); a parent is centred over its
children. Boxes are sized from their text, so names and parameters stay legible.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from xml.sax.saxutils import escape

from pogs_bt.mission.model import ViewNode
from pogs_bt.viz.style import CATEGORY_FILL, STATUS_COLOURS, label, params_text

CHAR_W = 6.6  # px per character at font-size 11 (Helvetica-ish average)
BOX_H = 40.0
H_GAP = 14.0
V_GAP = 34.0
PAD = 16.0


@dataclass
class _Box:
    node: ViewNode
    width: float
    band: float = 0.0
    x: float = 0.0  # centre
    y: float = 0.0  # top
    children: list[_Box] = field(default_factory=list)


def _measure(node: ViewNode) -> _Box:
    title, params = label(node), params_text(node, limit=2)
    width = max(len(title), len(params)) * CHAR_W + 20
    box = _Box(node, max(width, 60.0), children=[_measure(c) for c in node.children])
    kids = sum(c.band for c in box.children) + H_GAP * max(0, len(box.children) - 1)
    box.band = max(box.width, kids)
    return box


def _place(box: _Box, left: float, depth: int) -> None:
    box.y = PAD + depth * (BOX_H + V_GAP)
    kids = sum(c.band for c in box.children) + H_GAP * max(0, len(box.children) - 1)
    cursor = left + (box.band - kids) / 2
    for child in box.children:
        _place(child, cursor, depth + 1)
        cursor += child.band + H_GAP
    if box.children:
        box.x = (box.children[0].x + box.children[-1].x) / 2
    else:
        box.x = left + box.band / 2


def _boxes(box: _Box):
    yield box
    for child in box.children:
        yield from _boxes(child)


def render_svg(root: ViewNode, statuses: dict[str, str] | None = None, title: str = "") -> str:
    top = _measure(root)
    _place(top, PAD, 1 if title else 0)
    boxes = list(_boxes(top))
    width = top.band + 2 * PAD
    height = max(b.y for b in boxes) + BOX_H + PAD
    out = [
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width:.0f}" height="{height:.0f}" '
        f'viewBox="0 0 {width:.0f} {height:.0f}" font-family="Helvetica, Arial, sans-serif">',
        '<rect width="100%" height="100%" fill="#ffffff"/>',
    ]
    if title:
        out.append(
            f'<text x="{PAD}" y="{PAD + 14}" font-size="14" font-weight="bold">'
            f"{escape(title)}</text>"
        )
    for box in boxes:
        for child in box.children:
            out.append(
                f'<path d="M{box.x:.1f},{box.y + BOX_H:.1f} '
                f"C{box.x:.1f},{box.y + BOX_H + V_GAP / 2:.1f} "
                f'{child.x:.1f},{child.y - V_GAP / 2:.1f} {child.x:.1f},{child.y:.1f}" '
                'fill="none" stroke="#777" stroke-width="1.2"/>'
            )
    for box in boxes:
        node = box.node
        fill = CATEGORY_FILL.get(node.category, "#fff")
        stroke, stroke_w = "#555", 1.2
        if statuses is not None:
            stroke = STATUS_COLOURS.get(statuses.get(node.path, "INVALID"), "#9a9a9a")
            stroke_w = 3.0
        x0 = box.x - box.width / 2
        rx = {"composite": 2, "decorator": 10, "condition": 20, "action": 6}.get(node.category, 6)
        dash = ' stroke-dasharray="5,3"' if node.category == "decorator" else ""
        out.append(
            f'<g class="node {node.category}" data-path="{escape(node.path)}">'
            f"<title>{escape(node.path)}</title>"
            f'<rect x="{x0:.1f}" y="{box.y:.1f}" width="{box.width:.1f}" height="{BOX_H}" '
            f'rx="{rx}" fill="{fill}" stroke="{stroke}" stroke-width="{stroke_w}"{dash}/>'
        )
        weight = ' font-weight="bold"' if node.category == "composite" else ""
        params = params_text(node, limit=2)
        ty = box.y + (16 if params else 24)
        out.append(
            f'<text x="{box.x:.1f}" y="{ty:.1f}" font-size="11" text-anchor="middle"{weight}>'
            f"{escape(label(node))}</text>"
        )
        if params:
            out.append(
                f'<text x="{box.x:.1f}" y="{box.y + 31:.1f}" font-size="9.5" fill="#444" '
                f'text-anchor="middle">{escape(params)}</text>'
            )
        out.append("</g>")
    out.append("</svg>")
    return "\n".join(out) + "\n"

"""``pogs-bt run --live``: the tree redrawn in the terminal with statuses and feedback."""

from __future__ import annotations

import time

from rich.console import Console
from rich.live import Live
from rich.text import Text
from rich.tree import Tree

from pogs_bt.executive import Executive, StatusChange
from pogs_bt.mission.model import ViewNode
from pogs_bt.viz.style import STATUS_MARK_UNICODE, label, params_text

_STYLE = {"SUCCESS": "green", "FAILURE": "red", "RUNNING": "yellow", "INVALID": "dim"}


class LiveTreeView:
    """An executive observer that redraws at most ``max_hz`` times a second (wall clock)."""

    def __init__(
        self, view: ViewNode, console: Console | None = None, max_hz: float = 10.0
    ) -> None:
        self.view = view
        self.console = console or Console(stderr=True)
        self.min_interval = 1.0 / max_hz
        self._last = 0.0
        self.statuses: dict[str, str] = {}
        self.feedback: dict[str, str] = {}
        self._live = Live(self._render(0.0, 0), console=self.console, auto_refresh=False)

    def __enter__(self) -> LiveTreeView:
        self._live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self._live.update(self._render(self._t, self._tick), refresh=True)
        self._live.__exit__(None, None, None)

    _t = 0.0
    _tick = 0

    def __call__(self, executive: Executive, changes: list[StatusChange]) -> None:
        for node in executive.nodes:
            path = executive.path_of(node)
            self.statuses[path] = node.status.value
            self.feedback[path] = node.feedback_message
        self._t, self._tick = executive.runtime.clock.now(), executive.tick_count
        now = time.monotonic()
        if now - self._last >= self.min_interval:
            self._last = now
            self._live.update(self._render(self._t, self._tick), refresh=True)

    def _line(self, node: ViewNode) -> Text:
        status = self.statuses.get(node.path, "INVALID")
        text = Text(f"{STATUS_MARK_UNICODE[status]} ", style=_STYLE[status])
        text.append(label(node), style="bold" if node.category == "composite" else "")
        params = params_text(node, limit=2)
        if params:
            text.append(f"  {params}", style="dim")
        note = self.feedback.get(node.path, "")
        if note and status != "INVALID":
            text.append(f"  — {note}", style=_STYLE[status])
        return text

    def _render(self, t: float, tick: int) -> Tree:
        tree = Tree(Text(f"t={t:8.2f} s  tick {tick}", style="bold cyan"))

        def add(parent: Tree, node: ViewNode) -> None:
            branch = parent.add(self._line(node))
            for child in node.children:
                add(branch, child)

        add(tree, self.view)
        return tree

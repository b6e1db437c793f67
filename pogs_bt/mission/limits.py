"""How much input a mission may be: file size, YAML nesting and aliases, includes, nodes.

A mission is data from whoever wrote it; these bounds keep a hostile or broken one from
hanging ``validate`` or exhausting memory (a FIFO, ``/dev/zero``, a billion-laughs
alias bomb, a subtree that includes itself twice 24 levels deep). Each can be raised
for an unusual but honest mission through an environment variable of the same name in
capitals with the ``POGS_BT_`` prefix, e.g. ``POGS_BT_MAX_FILE_BYTES=4000000``.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

from pogs_bt.errors import PogsError


@dataclass(frozen=True)
class InputLimits:
    """Bounds on one mission load (the mission file with every subtree it includes)."""

    max_file_bytes: int = 1_000_000  # bytes per file read (mission, subtree, site file)
    max_depth: int = 64  # YAML nesting levels of mappings and lists
    max_aliases: int = 1_000  # YAML alias uses (*name) per file
    max_expanded_nodes: int = 200_000  # YAML nodes per file once aliases are expanded
    max_includes: int = 500  # subtree files included, in all
    max_include_depth: int = 16  # subtrees within subtrees
    max_tree_nodes: int = 20_000  # nodes of the whole tree
    max_tree_depth: int = 100  # levels of the tree, through its subtrees


def input_limits() -> InputLimits:
    """The defaults, with any ``POGS_BT_<FIELD>`` environment overrides (positive ints)."""
    overrides: dict[str, int] = {}
    for f in dataclasses.fields(InputLimits):
        name = f"POGS_BT_{f.name.upper()}"
        text = os.environ.get(name)
        if text is None:
            continue
        try:
            value = int(text)
        except ValueError:
            value = 0
        if value <= 0:
            raise PogsError(f"{name} must be a positive whole number, got {text!r}")
        overrides[f.name] = value
    return InputLimits(**overrides)

"""Missions: YAML -> validated model -> py_trees tree.

Names are imported lazily so that subsystems can import
``pogs_bt.mission.sections`` to register their settings without pulling in the
loader (which imports every behaviour).
"""

from __future__ import annotations

from typing import Any

__all__ = ["Mission", "NodeDef", "ViewNode", "build", "load", "validate_files"]

_WHERE = {
    "build": "pogs_bt.mission.builder",
    "load": "pogs_bt.mission.loader",
    "validate_files": "pogs_bt.mission.loader",
    "Mission": "pogs_bt.mission.model",
    "NodeDef": "pogs_bt.mission.model",
    "ViewNode": "pogs_bt.mission.model",
}


def __getattr__(name: str) -> Any:
    if name in _WHERE:
        import importlib

        return getattr(importlib.import_module(_WHERE[name]), name)
    raise AttributeError(name)

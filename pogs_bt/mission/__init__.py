"""Missions: YAML -> validated model -> py_trees tree."""

from pogs_bt.mission.builder import build
from pogs_bt.mission.loader import load, validate_files
from pogs_bt.mission.model import Mission, NodeDef, ViewNode

__all__ = ["Mission", "NodeDef", "ViewNode", "build", "load", "validate_files"]

"""The simulator's truth is an observer of the run: behaviours, perception and the
manipulation layer never import the simulator or read its truth; observers add to the
events they are shown, and what they are attached is never recorded."""

from __future__ import annotations

import ast
import json
from pathlib import Path

import numpy as np

import pogs_bt
from pogs_bt.clock import SimClock
from pogs_bt.runtime import EventLog

PACKAGE = Path(pogs_bt.__file__).parent
# the code that decides what the robot does, and so must run the same on a real cell
DECIDING = ("behaviors", "perception", "manipulation")
# what only the simulator knows: its ground-truth service, the truth offsets a model
# trained there carries, the true pose a tracking record may be given, its true depth
# and instance map
TRUTH_ATTRIBUTES = {"truth", "T_true"}
TRUTH_STRINGS = {"sim_truth", "true_depth", "instance"}


def _imports_sim(node: ast.AST, module: str) -> bool:
    """Does an import node bring in ``pogs_bt.sim`` (absolutely or relatively)?"""
    if isinstance(node, ast.Import):
        return any(a.name == "pogs_bt.sim" or a.name.startswith("pogs_bt.sim.") for a in node.names)
    if isinstance(node, ast.ImportFrom):
        if node.level == 0:
            name = node.module or ""
        else:  # relative: resolve against the importing module's package
            base = module.split(".")[: -node.level]
            name = ".".join([*base, *([node.module] if node.module else [])])
        if name == "pogs_bt.sim" or name.startswith("pogs_bt.sim."):
            return True
        return name == "pogs_bt" and any(a.name == "sim" for a in node.names)
    return False


def _truth_reads(tree: ast.AST) -> list[str]:
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Attribute) and node.attr in TRUTH_ATTRIBUTES:
            found.append(f"line {node.lineno}: .{node.attr}")
        if isinstance(node, ast.Constant) and node.value in TRUTH_STRINGS:
            found.append(f"line {node.lineno}: {node.value!r}")
    return found


def test_no_deciding_module_imports_the_simulator_or_reads_its_truth() -> None:
    scanned, problems = 0, []
    for folder in DECIDING:
        for path in sorted((PACKAGE / folder).rglob("*.py")):
            rel = path.relative_to(PACKAGE.parent).with_suffix("")
            module = ".".join(rel.parts)
            if rel.name == "__init__":
                module = ".".join(rel.parts[:-1]) + ".__init__"
            tree = ast.parse(path.read_text(encoding="utf-8"), str(path))
            scanned += 1
            for node in ast.walk(tree):
                if _imports_sim(node, module):
                    problems.append(f"{path}: line {node.lineno} imports pogs_bt.sim")
            problems += [f"{path}: {what}" for what in _truth_reads(tree)]
    assert scanned > 60, scanned  # the folders were found and read
    assert not problems, "\n".join(problems)


def test_the_layers_under_the_behaviours_import_no_tree_and_no_blackboard() -> None:
    """manipulation/, perception/ and motion/ take their inputs explicitly: no py_trees,
    no blackboard, no behaviour module (the behaviours are thin over them)."""
    banned = ("py_trees", "pogs_bt.behaviors", "pogs_bt.blackboard")
    problems = []
    for folder in ("manipulation", "perception", "motion"):
        for path in sorted((PACKAGE / folder).rglob("*.py")):
            for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                    names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
                for name in names:
                    if any(name == b or name.startswith(b + ".") for b in banned):
                        problems.append(f"{path}: line {node.lineno} imports {name}")
    assert not problems, "\n".join(problems)


def test_the_scan_catches_an_import_of_the_simulator_and_a_read_of_its_truth() -> None:
    """The boundary check itself: each form it must catch, caught."""
    for source in (
        "import pogs_bt.sim.world",
        "from pogs_bt.sim.truth import sim_truth_fn",
        "from pogs_bt import sim",
        "from ..sim import observer",
    ):
        node = ast.parse(source).body[0]
        assert _imports_sim(node, "pogs_bt.behaviors.grasp"), source
    assert not _imports_sim(ast.parse("from ..simple import x").body[0], "pogs_bt.behaviors.a")
    assert _truth_reads(ast.parse("world.truth.object_poses()"))
    assert _truth_reads(ast.parse("frame.extras['instance']"))
    assert not _truth_reads(ast.parse("svc.tracker.track(name).T_world_obj"))


def test_observers_add_to_an_event_and_what_they_are_attached_is_not_recorded(
    tmp_path: Path,
) -> None:
    log = EventLog(SimClock())
    log.open(tmp_path / "events.jsonl")
    seen = []

    def observer(event: dict, attach: dict) -> dict | None:
        seen.append((event["event"], sorted(attach)))
        if event["event"] == "verified":
            return {"true_error_m": float(np.linalg.norm(attach["T_goal"][:2, 3]))}
        return None

    log.observers.append(observer)
    event = log.emit("verified", node="/v", attach={"T_goal": np.eye(4)}, object="iron")
    log.emit("tracking_step", record=False, attach={"records": []})
    log.emit("grasped", object="iron")
    log.close()
    assert event["true_error_m"] == 0.0 and event["object"] == "iron"
    assert seen == [("verified", ["T_goal"]), ("tracking_step", ["records"]), ("grasped", [])]
    lines = [json.loads(x) for x in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert [x["event"] for x in lines] == ["verified", "grasped"]  # the step only observed
    assert lines[0]["true_error_m"] == 0.0 and "T_goal" not in lines[0]
    assert [e["event"] for e in log.events] == ["verified", "grasped"]


def test_without_an_observer_events_carry_the_belief_alone() -> None:
    log = EventLog(SimClock())
    event = log.emit("verified", attach={"T_goal": np.eye(4)}, object="iron", ok=True)
    assert set(event) == {"t", "event", "node", "object", "ok"}

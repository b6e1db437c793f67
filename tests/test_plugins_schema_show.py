"""Plugin discovery, the generated schema, pictures in every format, the CLI."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import jsonschema
import pytest
import yaml

from pogs_bt.cli import main
from pogs_bt.mission import ViewNode, load
from pogs_bt.mission.schema import mission_schema
from pogs_bt.plugins import REGISTRY
from pogs_bt.viz.graph import render_dot, render_mermaid, render_png
from pogs_bt.viz.svg import render_svg
from pogs_bt.viz.text import render_text

ROOT = Path(__file__).resolve().parent.parent
MISSIONS = sorted((ROOT / "missions").glob("*.yaml"))
EXAMPLE = ROOT / "examples/pogs_bt_example_plugin"


def test_entry_point_plugins_are_discovered(tmp_path, monkeypatch):
    """A package advertising `pogs_bt.behaviors` is found with no mention in the mission."""
    pkg = tmp_path / "site"
    (pkg / "ep_plugin_demo").mkdir(parents=True)
    (pkg / "ep_plugin_demo/__init__.py").write_text(
        textwrap.dedent(
            """
            from py_trees.common import Status
            from pogs_bt.behaviors.base import PogsBehaviour
            from pogs_bt.plugins import behavior

            @behavior
            class Hello(PogsBehaviour):
                type_name = "ep_hello"
                summary = "Say hello from an installed plugin."

                def update(self):
                    return Status.SUCCESS
            """
        )
    )
    dist = pkg / "ep_plugin_demo-1.0.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: ep-plugin-demo\nVersion: 1.0\n")
    (dist / "entry_points.txt").write_text("[pogs_bt.behaviors]\ndemo = ep_plugin_demo\n")
    monkeypatch.syspath_prepend(str(pkg))
    assert "ep_hello" not in REGISTRY.types
    loaded = REGISTRY.rescan_entry_points()
    assert "demo" in loaded
    assert REGISTRY.get("ep_hello").origin == "ep_plugin_demo"


def test_example_plugin_package_installs_and_its_mission_runs(tmp_path):
    """Install the example plugin (offline, no deps) into a throwaway target and run its mission."""
    target = tmp_path / "target"
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "install",
            "--no-deps",
            "--no-build-isolation",
            "--quiet",
            "--target",
            str(target),
            str(EXAMPLE),
        ],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 0, proc.stderr
    assert list(target.glob("pogs_bt_example_plugin-*.dist-info/entry_points.txt"))
    mission = tmp_path / "m.yaml"
    # no plugins: list -- found through the installed entry point
    mission.write_text(
        "mission: ep\nworld: {backend: empty}\ntree:\n  sequence:\n    children:\n"
        "      - countdown: {start: 2, result: '{n}'}\n      - is_even: {key: n}\n"
    )
    env = {"PYTHONPATH": str(target), "PATH": "/usr/bin:/bin"}
    run = subprocess.run(
        [sys.executable, "-m", "pogs_bt.cli", "run", str(mission), "--out", str(tmp_path / "run")],
        capture_output=True,
        text=True,
        env=env,
    )
    assert run.returncode == 0, run.stderr
    assert "SUCCEEDED" in run.stdout


@pytest.mark.parametrize("mission", MISSIONS, ids=[m.name for m in MISSIONS])
def test_schema_validates_shipped_missions(mission):
    schema = mission_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    jsonschema.validate(yaml.safe_load(mission.read_text()), schema)


def test_schema_rejects_unknown_node_and_parameter():
    schema = mission_schema()
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"mission": "m", "tree": {"wiat": {"duration": 1}}}, schema)
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate({"mission": "m", "tree": {"wait": {"durr": 1}}}, schema)
    jsonschema.validate({"mission": "m", "tree": {"wait": {"duration": "{t}"}}}, schema)


# missions that train a scene model and manipulate take minutes each on a CPU: their own
# tests run them small (test_scene_missions, test_manipulation); whole, they are `slow`
LONG = {"scan_and_train", "track_demo", "object_reset", "tool_servo", "quickstart"}
QUICK = [m for m in MISSIONS if m.stem not in LONG]


@pytest.mark.parametrize("mission", MISSIONS, ids=[m.name for m in MISSIONS])
def test_shipped_missions_validate(mission):
    assert main(["-q", "validate", str(mission)]) == 0


@pytest.mark.parametrize("mission", QUICK, ids=[m.name for m in QUICK])
def test_quick_shipped_missions_run(mission, tmp_path):
    assert main(["-q", "run", str(mission), "--out", str(tmp_path / "run")]) == 0


@pytest.mark.slow
@pytest.mark.parametrize("mission", sorted(LONG))
def test_long_shipped_missions_run(mission, tmp_path):
    path = ROOT / "missions" / f"{mission}.yaml"
    assert main(["-q", "run", str(path), "--out", str(tmp_path / "run")]) == 0


def _view():
    return ViewNode.from_def(load(ROOT / "missions/subtree_demo.yaml").root)


def test_text_pictures_show_every_node_and_statuses():
    view = _view()
    uni, asc = render_text(view), render_text(view, unicode=False)
    for node in view.walk():
        assert node.name in uni and node.name in asc
    assert "⛨" in uni and asc.isascii()
    marked = render_text(view, statuses={"main": "RUNNING"}, feedback={"main": "busy"})
    assert marked.startswith("* ") and "-- busy" in marked


def test_dot_and_mermaid_have_one_node_per_tree_node():
    view = _view()
    n = len(list(view.walk()))
    dot = render_dot(view)
    assert dot.count(" -> ") == n - 1 and "hexagon" in dot and "ellipse" in dot
    mermaid = render_mermaid(view, statuses={"main": "SUCCESS"})
    assert mermaid.startswith("flowchart TD") and mermaid.count(" --> ") == n - 1
    assert "class n0 success" in mermaid


def test_svg_is_valid_xml_without_graphviz():
    import xml.etree.ElementTree as ET

    view = _view()
    svg = render_svg(view, statuses={"main": "FAILURE"})
    root = ET.fromstring(svg)
    groups = root.findall("{http://www.w3.org/2000/svg}g")
    assert len(groups) == len(list(view.walk()))
    assert "#d0392b" in svg  # the failed root is drawn red


def test_png_needs_graphviz_and_says_so(monkeypatch):
    dot = render_dot(_view())
    if shutil.which("dot") is None:
        from pogs_bt.errors import PogsError

        with pytest.raises(PogsError, match="apt-get install graphviz"):
            render_png(dot)
    else:
        assert render_png(dot).startswith(b"\x89PNG")
    monkeypatch.setattr(shutil, "which", lambda name: None)
    from pogs_bt.errors import PogsError

    with pytest.raises(PogsError, match="use --format svg"):
        render_png(dot)


def test_show_run_directory_at_a_time(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["-q", "run", str(ROOT / "missions/subtree_demo.yaml"), "--out", str(out)]) == 0
    capsys.readouterr()
    assert main(["show", str(out), "--at", "1.0", "-f", "ascii"]) == 0
    early = capsys.readouterr().out
    assert main(["show", str(out), "-f", "ascii"]) == 0
    end = capsys.readouterr().out
    # at t=1 s the long wait is still running; at the end it has been halted by the guard
    assert "* [*] long_work" in early
    assert "- [*] long_work" in end
    for fmt in ("svg", "dot", "mermaid", "unicode"):
        target = tmp_path / f"pic.{fmt}"
        assert main(["show", str(out), "-f", fmt, "-o", str(target)]) == 0
        assert target.stat().st_size > 100


def test_validate_reports_all_files_and_exits_2(tmp_path, capsys):
    good = ROOT / "missions/subtree_demo.yaml"
    bad = tmp_path / "bad.yaml"
    bad.write_text("mission: b\nworld: {backend: empty}\ntree:\n  wiat: {}\n")
    assert main(["validate", str(good), str(bad)]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:4:3:" in err and "did you mean 'wait'" in err
    assert "1 problem(s) in 1 of 2 file(s)" in err


def test_mission_error_is_clean_exit_2_without_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("mission: b\ntree: [\n")
    proc = subprocess.run(
        [sys.executable, "-m", "pogs_bt.cli", "run", str(bad)], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr and "YAML syntax error" in proc.stderr


def test_plugins_lists_every_type_with_parameters(capsys):
    assert main(["plugins", "--json"]) == 0
    data = json.loads(capsys.readouterr().out)
    names = {d["name"] for d in data}
    assert {
        "sequence",
        "selector",
        "parallel",
        "retry",
        "timeout",
        "repeat",
        "inverter",
        "force_success",
        "force_failure",
        "one_shot",
        "guard",
        "wait",
        "log",
        "set",
        "check",
        "succeed",
        "fail",
        "subtree",
    } <= names
    wait = next(d for d in data if d["name"] == "wait")
    assert wait["params"][0]["name"] == "duration" and wait["params"][0]["default"] == 1.0
    assert main(["plugins", "--markdown"]) == 0
    assert "### `retry`" in capsys.readouterr().out


def test_the_behaviours_reference_page_is_the_one_the_code_generates():
    from pogs_bt.viz.docs import behaviours_markdown

    REGISTRY.ensure_loaded()
    ours = [REGISTRY.types[n] for n in sorted(REGISTRY.types)]
    ours = [t for t in ours if t.origin.startswith("pogs_bt.")]  # not the tests' plugins
    page = (Path(__file__).resolve().parent.parent / "docs" / "behaviours.md").read_text()
    generated = behaviours_markdown(ours)
    # the page is the generated text under a one-line header
    assert page.split("\n", 1)[1] == generated, (
        "docs/behaviours.md is out of date: pogs-bt plugins --markdown regenerates it"
    )


def test_live_view_redraws_statuses_and_feedback(tmp_path):
    import io

    from rich.console import Console

    from pogs_bt.runner import prepare
    from pogs_bt.viz.live import LiveTreeView

    mission = load(ROOT / "missions/subtree_demo.yaml")
    buffer = io.StringIO()
    live = LiveTreeView(
        ViewNode.from_def(mission.root),
        console=Console(file=buffer, width=200, force_terminal=False),
        max_hz=1e6,
    )
    frames: list[str] = []

    def grab(executive, changes):
        if abs(executive.runtime.clock.now() - 1.0) < 1e-6:
            out = Console(file=io.StringIO(), width=200)
            out.print(live._render(1.0, executive.tick_count))
            frames.append(out.file.getvalue())

    run = prepare(mission, None, [live, grab])
    with live:
        result = run.executive.run(handle_signals=False)
    assert result.exit_code == 0
    assert frames, "no frame at t = 1 s"
    assert "* long_work [wait]" in frames[0] and "s left" in frames[0]  # RUNNING with feedback
    final = buffer.getvalue()
    assert "✓ main [sequence]" in final and "- long_work [wait]" in final  # halted by the guard


def test_plugins_lists_the_belief_each_behaviour_reads_and_writes(capsys):
    """What grasp, place and verify share through the robot's belief is declared and
    listed, like their blackboard keys."""
    assert main(["plugins", "--json"]) == 0
    belief = {d["name"]: d["belief"] for d in json.loads(capsys.readouterr().out)}
    assert "held" in belief["grasp"]["writes"]
    assert belief["place"]["needs"] == ["held"] and "last_placement" in belief["place"]["writes"]
    assert belief["verify"]["needs"] == ["last_placement"]
    assert belief["wait"] == {"reads": [], "writes": [], "needs": []}

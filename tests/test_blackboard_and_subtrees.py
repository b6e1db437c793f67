"""Blackboard references, scopes, subtree arguments/remaps/cycles, --set overrides."""

from __future__ import annotations

import pytest

from pogs_bt import blackboard
from pogs_bt.errors import MissionError
from pogs_bt.mission import load
from pogs_bt.runner import run_mission

HEADER = "mission: m\nworld: {backend: empty}\n"


def run(path, overrides=None):
    result, run_ = run_mission(
        path, overrides, record=False, plugin_modules=["pogs_bt_example_plugin"]
    )
    return result, run_


def test_whole_value_reference_keeps_type_and_is_read_at_tick_time(write):
    path = write(
        "m.yaml",
        HEADER
        + """
blackboard: {delay: 0.5}
tree:
  sequence:
    children:
      - set: {key: delay, value: 1.5}
      - wait: {duration: "{delay}"}
""",
    )
    result, run_ = run(path)
    assert result.exit_code == 0
    # 1.5 s written just before the wait: the wait read the new value, not the load-time one
    assert run_.runtime.clock.now() == pytest.approx(1.5, abs=0.06)


def test_reference_of_wrong_type_fails_naming_node_and_key(write):
    path = write(
        "m.yaml",
        HEADER + "blackboard: {delay: soon}\ntree:\n  wait: {name: w, duration: '{delay}'}\n",
    )
    result, _ = run(path)
    assert result.exit_code == 1
    assert result.failed_node == "w"
    assert "{delay}" in result.message and "soon" in result.message


def test_template_string_interpolates_values(write):
    path = write(
        "m.yaml",
        HEADER
        + """
blackboard: {who: iron, n: 3}
tree:
  sequence:
    children:
      - log: {message: "picked {who} after {n} tries {{literal}}"}
""",
    )
    result, run_ = run(path)
    assert result.exit_code == 0
    assert run_.runtime.events.of_kind("log")[0]["message"] == "picked iron after 3 tries {literal}"


def test_output_written_to_named_key(write):
    path = write(
        "m.yaml",
        HEADER
        + """
plugins: [pogs_bt_example_plugin]
tree:
  sequence:
    children:
      - countdown: {start: 2, result: "{my_ticks}"}
      - check: {key: my_ticks, op: "==", value: 2}
""",
    )
    result, _ = run(path)
    assert result.exit_code == 0
    assert blackboard.read("/my_ticks") == 2


SUBTREE = """
subtree: counter
params:
  step: {default: 1}
  label: {required: true}
tree:
  sequence:
    children:
      - set: {key: count, value: "${step}", mode: add}
      - log: {message: "${label} {count}"}
"""


def test_subtree_keys_live_in_their_own_namespace(write):
    write("trees/counter.yaml", SUBTREE)
    path = write(
        "m.yaml",
        HEADER
        + """
blackboard: {count: 100}
tree:
  sequence:
    children:
      - subtree: {file: counter, name: a, args: {step: 2, label: A}}
      - subtree: {file: counter, name: b, args: {label: B}}
""",
    )
    result, _ = run(path)
    assert result.exit_code == 0
    assert blackboard.read("/a/count") == 2
    assert blackboard.read("/b/count") == 1
    assert blackboard.read("/count") == 100  # untouched: no remap


def test_subtree_remap_writes_to_the_parent_key(write):
    write("trees/counter.yaml", SUBTREE)
    path = write(
        "m.yaml",
        HEADER
        + """
blackboard: {total: 10}
tree:
  subtree: {file: counter, name: a, args: {step: 5, label: A}, remap: {count: "{total}"}}
""",
    )
    result, _ = run(path)
    assert result.exit_code == 0
    assert blackboard.read("/total") == 15
    assert not blackboard.exists("/a/count")


def test_reference_passed_as_argument_reads_the_callers_key(write):
    write(
        "trees/waiter.yaml",
        "subtree: waiter\nparams: {how_long: 1}\ntree:\n  wait: {duration: '${how_long}'}\n",
    )
    path = write(
        "m.yaml",
        HEADER + "blackboard: {pause: 0.7}\ntree:\n"
        "  subtree: {file: waiter, name: w, args: {how_long: '{pause}'}}\n",
    )
    result, run_ = run(path)
    assert result.exit_code == 0
    assert run_.runtime.clock.now() == pytest.approx(0.7, abs=0.06)


def test_subtree_argument_errors(write):
    write("trees/counter.yaml", SUBTREE)
    path = write("m.yaml", HEADER + "tree:\n  subtree: {file: counter, args: {stepp: 2}}\n")
    with pytest.raises(MissionError) as info:
        load(path)
    text = str(info.value)
    assert "has no parameter 'stepp'" in text and "did you mean 'step'" in text
    assert "needs argument 'label'" in text


def test_missing_subtree_file_lists_where_it_looked(write):
    path = write("m.yaml", HEADER + "tree:\n  subtree: {file: nowhere}\n")
    with pytest.raises(MissionError) as info:
        load(path)
    problem = info.value.problems[0]
    assert "subtree file 'nowhere' not found" in problem.message
    assert "searched" in problem.hint and problem.loc.line == 4


def test_include_cycle_is_an_error(write):
    write("trees/a.yaml", "subtree: a\ntree:\n  subtree: {file: b}\n")
    write("trees/b.yaml", "subtree: b\ntree:\n  sequence:\n    children: [{subtree: {file: a}}]\n")
    path = write("m.yaml", HEADER + "tree:\n  subtree: {file: a}\n")
    with pytest.raises(MissionError) as info:
        load(path)
    assert "include cycle: m.yaml -> a.yaml -> b.yaml -> a.yaml" in str(info.value)


def test_bundled_trees_are_found_from_anywhere(write):
    path = write(
        "m.yaml",
        HEADER + "tree:\n  retry:\n    attempts: 3\n    child:\n"
        "      subtree: {file: flaky_step, args: {failures: 1}}\n",
    )
    mission = load(path)
    assert mission.root.children[0].source.endswith("pogs_bt/trees/flaky_step.yaml")
    result, _ = run(path)
    assert result.exit_code == 0


def test_set_overrides_params_blackboard_and_sections(write):
    path = write(
        "m.yaml",
        HEADER
        + """
params: {wait_s: 1.0}
blackboard: {pick_query: shoe}
tree:
  sequence:
    children:
      - wait: {duration: "${wait_s}"}
      - check: {key: pick_query, op: "==", value: clothes iron}
""",
    )
    result, run_ = run(path, ["wait_s=0.25", "pick_query=clothes iron", "executive.rate_hz=100"])
    assert result.exit_code == 0
    assert run_.mission.section("executive").rate_hz == 100
    assert run_.runtime.clock.now() == pytest.approx(0.25, abs=0.011)


def test_set_of_unknown_name_is_an_error_with_hint(write):
    path = write("m.yaml", HEADER + "params: {pick_query: a}\ntree: succeed\n")
    with pytest.raises(MissionError) as info:
        load(path, ["pick_qery=b"])
    assert "did you mean 'pick_query'" in info.value.problems[0].hint


def test_absolute_reference_escapes_the_subtree_scope(write):
    write("trees/reader.yaml", "subtree: reader\ntree:\n  check: {key: /flag, op: truthy}\n")
    path = write("m.yaml", HEADER + "blackboard: {flag: true}\ntree:\n  subtree: {file: reader}\n")
    result, _ = run(path)
    assert result.exit_code == 0


def test_references_inside_a_list_are_read_at_tick_time(write):
    """``objects: ["${object}"]`` in a subtree, with object = "{pick.name}", must reach the
    behaviour as the picked name, not as the text of the reference."""
    write(
        "trees/lister.yaml",
        "subtree: lister\nparams: {item: {}}\ntree:\n"
        "  set: {key: /names, value: ['${item}', fixed]}\n",
    )
    path = write(
        "m.yaml",
        HEADER + "blackboard: {pick: {name: iron}}\ntree:\n  sequence:\n    children:\n"
        "      - set: {key: pick, value: {name: jigsaw}}\n"
        "      - subtree: {file: lister, args: {item: '{pick.name}'}}\n",
    )
    result, _ = run(path)
    assert result.exit_code == 0, result.message
    assert blackboard.read("/names") == ["jigsaw", "fixed"]


def test_the_rescan_in_the_recovery_subtree_scans_with_the_missions_mask_source():
    """recover_tracking's rescan takes its masks from the mission (through pick and
    reset_object), not the simulator's detector hard-coded: tabletop on a real cell."""
    from pathlib import Path

    from pogs_bt.mission import load

    mission_file = Path(__file__).resolve().parent.parent / "missions" / "quickstart.yaml"
    for given, expected in ((None, "auto"), ("tabletop", "tabletop")):
        mission = load(mission_file, [f"masks={given}"] if given else [])
        scans = {n.path: n.values.get("masks") for n in mission.root.walk() if n.type == "scan"}
        rescans = [m for path, m in scans.items() if path.endswith("/rescan")]
        assert len(rescans) == 2 and set(rescans) == {expected}, scans  # pick and put back
        assert set(scans.values()) == {expected}

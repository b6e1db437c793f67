"""Every way a mission can be wrong gives a located, readable problem (never a traceback)."""

from __future__ import annotations

import pytest

from pogs_bt.errors import MissionError
from pogs_bt.mission import load

HEADER = "mission: m\nworld: {backend: empty}\n"

# (case id, mission text, expected message fragment, expected line, expected hint fragment)
BAD_MISSIONS = [
    (
        "unknown_type",
        HEADER + "tree:\n  sequnce:\n    children: [succeed]\n",
        "unknown node type 'sequnce'",
        4,
        "did you mean 'sequence'",
    ),
    (
        "unknown_param",
        HEADER + "tree:\n  wait: {durration: 1}\n",
        "unknown parameter 'durration' for 'wait'",
        4,
        "did you mean 'duration'",
    ),
    (
        "missing_param",
        HEADER + "tree:\n  timeout:\n    child: succeed\n",
        "'timeout' needs parameter 'duration'",
        4,
        "",
    ),
    (
        "wrong_type",
        HEADER + "tree:\n  wait: {duration: soon}\n",
        "parameter 'duration' of 'wait'",
        4,
        "Seconds",
    ),
    (
        "out_of_range",
        HEADER + "tree:\n  retry:\n    attempts: 0\n    child: succeed\n",
        "greater than or equal to 1",
        5,
        "",
    ),
    (
        "bad_literal",
        HEADER + "tree:\n  log: {message: hi, level: loud}\n",
        "parameter 'level' of 'log'",
        4,
        "",
    ),
    (
        "duplicate_names",
        HEADER + "tree:\n  sequence:\n    children:\n"
        "      - wait: {name: a}\n      - succeed: {name: a}\n",
        "both named 'a'",
        7,
        "the first is at",
    ),
    (
        "yaml_syntax",
        HEADER + "tree:\n  sequence: {children: [succeed\n",
        "YAML syntax error",
        5,
        "",
    ),
    (
        "duplicate_yaml_key",
        HEADER + "tree:\n  wait: {duration: 1, duration: 2}\n",
        "duplicate key 'duration'",
        4,
        "",
    ),
    (
        "missing_children",
        HEADER + "tree:\n  sequence: {name: s}\n",
        "needs a non-empty 'children' list",
        4,
        "",
    ),
    (
        "child_on_leaf",
        HEADER + "tree:\n  wait: {child: succeed}\n",
        "'child' is not allowed",
        4,
        "leaves have no children",
    ),
    (
        "two_keys",
        HEADER + "tree:\n  sequence: {children: [succeed]}\n  wait: {}\n",
        "expected a node",
        4,
        "several keys",
    ),
    (
        "unknown_top_key",
        HEADER + "blackbored: {}\ntree: succeed\n",
        "unknown top-level key 'blackbored'",
        3,
        "did you mean 'blackboard'",
    ),
    (
        "unknown_section_key",
        HEADER + "executive: {rate: 5}\ntree: succeed\n",
        "unknown key 'executive.rate'",
        3,
        "did you mean 'rate_hz'",
    ),
    (
        "section_range",
        HEADER + "executive: {rate_hz: -1}\ntree: succeed\n",
        "executive.rate_hz",
        3,
        "",
    ),
    ("no_tree", HEADER, "a mission needs a 'tree'", 1, ""),
    (
        "unknown_bb_key",
        HEADER + "blackboard: {target: 1}\ntree:\n  wait: {duration: '{targt}'}\n",
        "reads blackboard key /targt, which nothing writes",
        5,
        "did you mean '/target'",
    ),
    (
        "belief_nothing_writes",
        HEADER
        + "tree:\n  sequence:\n    children:\n      - wait: {duration: 1}\n      - verify: {}\n",
        "'verify' needs the robot's belief 'last_placement', which no node of this mission",
        7,
        "a 'place' before it writes it",
    ),
    (
        "service_the_world_lacks",
        HEADER + "tree:\n  sequence:\n    children:\n      - wait: {duration: 1}\n"
        "      - gripper: {action: open}\n",
        "'gripper' needs the world's gripper; world.backend empty offers nothing here",
        7,
        "",
    ),
    (
        "malformed_ref",
        HEADER + "tree:\n  wait: {duration: '{two words}'}\n",
        "looks like a blackboard reference",
        4,
        "",
    ),
    (
        "unknown_param_ref",
        HEADER + "params: {n: 2}\ntree:\n  retry: {attempts: '${m}', child: succeed}\n",
        "unknown parameter ${m}",
        5,
        "known: n",
    ),
    (
        "ref_on_control",
        HEADER + "blackboard: {n: 2}\ntree:\n  retry: {attempts: '{n}', child: succeed}\n",
        "cannot read the blackboard",
        5,
        "${param}",
    ),
    (
        "unknown_backend",
        "mission: m\nworld: {backend: sin}\ntree: succeed\n",
        "unknown world backend 'sin'",
        2,
        "",
    ),
    (
        "parallel_selected",
        HEADER + "tree:\n  parallel:\n    policy: selected\n    selected: [b]\n"
        "    children: [{succeed: {name: a}}]\n",
        "names 'b', which is not a child",
        6,
        "",
    ),
    (
        "guard_needs_condition",
        HEADER + "tree:\n  guard: {child: succeed}\n",
        "'guard' needs a 'condition'",
        4,
        "",
    ),
    (
        "bad_plugin",
        HEADER + "plugins: [no_such_module_xyz]\ntree: succeed\n",
        "plugin 'no_such_module_xyz' is not an installed pogs-bt plugin package",
        3,
        "--plugin no_such_module_xyz",
    ),
]


@pytest.mark.parametrize(
    "text,fragment,line,hint", [c[1:] for c in BAD_MISSIONS], ids=[c[0] for c in BAD_MISSIONS]
)
def test_bad_mission_is_reported_with_location_and_hint(write, text, fragment, line, hint):
    path = write("bad.yaml", text)
    with pytest.raises(MissionError) as info:
        load(path)
    matching = [p for p in info.value.problems if fragment in p.message]
    assert matching, f"no problem mentions {fragment!r}: {[str(p) for p in info.value.problems]}"
    problem = matching[0]
    assert problem.loc is not None and problem.loc.file == str(path)
    assert problem.loc.line == line, str(problem)
    assert hint in problem.hint


def test_node_path_is_reported(write):
    path = write(
        "m.yaml",
        HEADER + "tree:\n  sequence:\n    name: main\n    children:\n"
        "      - selector:\n          name: pick\n          children: [{wiat: {}}]\n",
    )
    with pytest.raises(MissionError) as info:
        load(path)
    assert info.value.problems[0].path == "main/pick"
    assert "[main/pick]" in str(info.value)


def test_all_problems_are_reported_not_only_the_first(write):
    path = write(
        "m.yaml",
        HEADER + "tree:\n  sequence:\n    children:\n      - wiat: {}\n      - wait: {durtion: 1}\n"
        "      - log: {}\n",
    )
    with pytest.raises(MissionError) as info:
        load(path)
    messages = " | ".join(p.message for p in info.value.problems)
    assert "unknown node type 'wiat'" in messages
    assert "unknown parameter 'durtion'" in messages
    assert "'log' needs parameter 'message'" in messages


def test_missing_file_is_a_clean_error(tmp_path):
    with pytest.raises(MissionError, match="cannot read"):
        load(tmp_path / "nope.yaml")

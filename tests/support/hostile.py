"""A generator of hostile inputs for ``pogs-bt validate`` / ``run`` (and a few other commands).

``hostile_cases(sandbox)`` returns every :class:`Case`: the files it writes into its sandbox
(text, bytes, a FIFO, a symlink, a big file written only when the case runs), the command
line, the exit code(s) it must end with and what its messages must (not) say. The harness
(``tests/test_hostile_inputs.py``) runs each one in a forked child with the sandbox as its
working directory, under a time and memory limit, and checks that nothing was written
outside the sandbox's ``runs/``.

Every hostile mission is a small edit of a mission that validates and runs (the ``control``
cases): ``world: {backend: empty}`` with ``tree: succeed`` where no robot is involved, the
simulated world where the case is about the robot or a behaviour that needs it.

Case ids are the same whatever the sandbox; the sandbox only decides absolute paths (names
under /tmp carry a token derived from it, so parallel sessions never share them).
"""

from __future__ import annotations

import hashlib
import random
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

MISSION = "hostile.yaml"  # the name of the mission file in every case's sandbox
MISSION_RE = re.escape(MISSION)

# A valid mission of nothing but a clock: validates and runs (exit 0) in well under a second.
BASE = "mission: base\nworld: {backend: empty}\ntree: succeed\n"
# The same in the simulated world (a robot, cameras, a scene): about a second more to start.
SIM_BASE = "mission: simbase\nworld: {backend: sim}\ntree: succeed\n"

ZEN_LINE = "Beautiful is better than ugly"  # what `import this` prints
PASSWD_LINE = "root:x:0:0"  # what /etc/passwd starts with: never echoed back
# tree.json of a run of BASE, as the recorder writes it
TREE_JSON = '{"type": "succeed", "name": "succeed", "path": "succeed", "category": "action"}\n'

Content = str | bytes | Callable[[], bytes]
Fragment = str | tuple[str, ...]  # a tuple: any one of them


@dataclass
class FileSpec:
    """Something a case puts in place before it runs, relative to its sandbox.

    ``path`` may climb out of the sandbox with ``..`` (a file beside it, for includes and
    symlinks that point outside); the harness checks those places too.
    """

    path: str
    content: Content = ""
    kind: Literal["file", "dir", "fifo", "symlink"] = "file"
    target: str = ""  # symlink target (absolute, or relative to the link's folder)

    def create(self, sandbox: Path) -> None:
        import os

        where = sandbox / self.path
        where.parent.mkdir(parents=True, exist_ok=True)
        if self.kind == "dir":
            where.mkdir(parents=True, exist_ok=True)
        elif self.kind == "fifo":
            os.mkfifo(where)
        elif self.kind == "symlink":
            where.symlink_to(self.target)
        else:
            data = self.content() if callable(self.content) else self.content
            if isinstance(data, str):
                where.write_text(data, encoding="utf-8")
            else:
                where.write_bytes(data)


@dataclass
class Case:
    """One hostile input and what must happen to it."""

    id: str
    kind: str  # limits | plugins | paths | unbounded | encoding | cli | control
    argv: list[str]
    files: list[FileSpec] = field(default_factory=list)
    exit_codes: tuple[int, ...] = (2,)
    # The message must name this file (a regex) ...
    located: str | None = MISSION_RE
    # ... followed by ':LINE:COL' when the input has a position (regex, so ints are fine).
    line: int | tuple[int, ...] | None = None  # a tuple: any one of them
    must_say: list[Fragment] = field(default_factory=list)  # case-insensitive
    must_not_say: list[str] = field(default_factory=list)
    must_not_exist: list[str] = field(default_factory=list)  # absolute paths or globs
    modules_not_imported: list[str] = field(default_factory=list)
    may_write: list[str] = field(default_factory=list)  # sandbox paths besides runs/
    expect_run_dir: bool = False  # a run directory with records must appear under runs/
    timeout_s: float | None = None  # None: the harness default
    note: str = ""

    def setup(self, sandbox: Path) -> None:
        sandbox.mkdir(parents=True, exist_ok=True)
        for spec in self.files:
            spec.create(sandbox)


def token(sandbox: Path) -> str:
    """A short name part unique to this sandbox, for paths outside it."""
    return hashlib.sha1(str(sandbox).encode()).hexdigest()[:10]


def line_of(text: str, needle: str) -> int:
    """1-based line of the first occurrence of ``needle`` in ``text``."""
    index = text.index(needle)
    return text.count("\n", 0, index) + 1


def _mission(text: str) -> list[FileSpec]:
    return [FileSpec(MISSION, text)]


def _validate_and_run(
    cases: list[Case],
    id_: str,
    kind: str,
    text: str | None = None,
    *,
    files: list[FileSpec] | None = None,
    needle: str | None = None,
    run_argv: list[str] | None = None,
    only: tuple[str, ...] = ("validate", "run"),
    **expect: Any,
) -> None:
    """Add ``id_-validate`` and ``id_-run`` for one mission (``needle``: where the problem is)."""
    specs = list(files or []) + (_mission(text) if text is not None else [])
    if needle is not None and text is not None and "line" not in expect:
        expect["line"] = line_of(text, needle)
    for command in only:
        argv = [command, MISSION] + (list(run_argv or []) if command == "run" else [])
        cases.append(Case(f"{id_}-{command}", kind, argv, files=list(specs), **expect))


# --- 1. NaN / inf / absurd robot and executive limits ------------------------------------


def _limit_cases(cases: list[Case]) -> None:
    sim = "mission: limits\nworld: {backend: sim}\n"

    def safety(
        id_: str,
        body: str,
        key: str,
        frag: Fragment | None = None,
        lines: tuple[int, ...] | None = None,
        also: tuple[str, ...] = ("robot.safety",),
    ) -> None:
        text = sim + "robot:\n  safety:\n" + body + "tree: succeed\n"
        expect: dict[str, object] = {"must_say": [frag or f"robot.{key}", *also]}
        if lines:
            expect["line"] = lines
        _validate_and_run(cases, id_, "limits", text, needle=body.strip(), **expect)

    safety("safety-table_z-nan", "    table_z: .nan\n", "safety.table_z")
    safety("safety-table_z-neg-inf", "    table_z: -.inf\n", "safety.table_z")
    safety(
        "safety-workspace_min-nan",
        "    workspace_min: [.nan, .nan, .nan]\n",
        "safety.workspace_min",
    )
    safety("safety-max_tcp_speed-inf", "    max_tcp_speed: .inf\n", "safety.max_tcp_speed")
    safety(
        "safety-max_joint_velocity-inf",
        "    max_joint_velocity: [.inf, .inf, .inf, .inf, .inf, .inf]\n",
        "safety.max_joint_velocity",
    )
    safety(
        "safety-max_joint_acceleration-nan",
        "    max_joint_acceleration: [.nan, 4, 4, 4, 4, 4]\n",
        "safety.max_joint_acceleration",
    )
    safety("safety-max_tcp_speed-1e9", "    max_tcp_speed: 1.0e9\n", "safety.max_tcp_speed")
    safety(
        "safety-joint_max-beyond-2pi",
        "    joint_max: [7.0, 7.0, 7.0, 7.0, 7.0, 7.0]\n",
        "safety.joint_max",
    )
    safety(
        "safety-workspace-inverted",
        "    workspace_min: [0.5, 0.5, 0.5]\n    workspace_max: [-0.5, -0.5, -0.5]\n",
        "",
        ("workspace_min", "workspace_max"),
        lines=(4, 5, 6),
    )
    # the home pose puts the TCP at x < 0: far outside this box
    safety(
        "safety-workspace-excludes-home",
        "    workspace_min: [0.9, 0.9, 0.9]\n    workspace_max: [1.0, 1.0, 1.0]\n",
        "",
        ("home", "initial_pose"),
        lines=(3, 4, 5, 6),
        also=("workspace",),
    )

    def robot(id_: str, body: str, key: str, needle: str | None = None) -> None:
        text = sim + "robot:\n" + body + "tree: succeed\n"
        _validate_and_run(
            cases, id_, "limits", text, needle=needle or body.strip(), must_say=[f"robot.{key}"]
        )

    robot("robot-frequency_hz-1e8", "  frequency_hz: 1.0e8\n", "frequency_hz")
    robot("robot-frequency_hz-inf", "  frequency_hz: .inf\n", "frequency_hz")
    robot("robot-tcp-xyz-nan", "  tcp: {xyz: [.nan, 0.0, 0.155]}\n", "tcp")
    robot(
        "robot-named_pose-nan",
        "  named_poses:\n    home: [.nan, -1.9, 1.9, -1.571, -1.571, 0.0]\n",
        "named_poses",
        needle="home:",
    )
    # the same rate with a motion to plan: 1e8 samples a second of a two-second move
    text = sim + "robot:\n  frequency_hz: 1.0e8\ntree:\n  move_joints: {pose: observe}\n"
    _validate_and_run(
        cases,
        "robot-frequency_hz-1e8-motion",
        "limits",
        text,
        needle="frequency_hz",
        only=("run",),
        must_say=["robot.frequency_hz"],
    )

    # --set on a valid mission: the same limits, located at --set
    def override(id_: str, setting: str, key: str, base: str = SIM_BASE) -> None:
        cases.append(
            Case(
                f"set-{id_}-run",
                "limits",
                ["run", MISSION, "--set", setting],
                files=_mission(base),
                located=None,
                must_say=["--set", key],
            )
        )

    override("table_z-nan", "robot.safety.table_z=nan", "robot.safety.table_z")
    override("table_z-dotnan", "robot.safety.table_z=.nan", "robot.safety.table_z")
    override(
        "workspace_min-nan",
        "robot.safety.workspace_min=[.nan,.nan,.nan]",
        "robot.safety.workspace_min",
    )
    override("max_tcp_speed-inf", "robot.safety.max_tcp_speed=.inf", "robot.safety.max_tcp_speed")
    override("max_tcp_speed-1e9", "robot.safety.max_tcp_speed=1e9", "robot.safety.max_tcp_speed")
    override("frequency_hz-1e8", "robot.frequency_hz=1e8", "robot.frequency_hz")
    override("rate_hz-tiny", "executive.rate_hz=1e-9", "executive.rate_hz", BASE)

    # the executive: a tick every 31 years on the wall clock; a limit of 31,000 years
    wall = "mission: slow\nworld: {backend: empty, clock: wall}\n"
    text = wall + "executive: {rate_hz: 1.0e-9}\ntree:\n  wait: {duration: 1.0}\n"
    _validate_and_run(
        cases,
        "executive-rate_hz-1e-9",
        "limits",
        text,
        needle="executive",
        must_say=["executive.rate_hz"],
    )
    text = (
        wall + "executive: {rate_hz: 1.0e-6, max_duration_s: 1.0e12}\n"
        "tree:\n  repeat: {count: forever, child: {wait: {duration: 1.0}}}\n"
    )
    _validate_and_run(
        cases,
        "executive-max_duration_s-1e12-tiny-rate",
        "limits",
        text,
        needle="executive",
        must_say=[("executive.max_duration_s", "executive.rate_hz")],
    )
    text = "mission: m\nworld: {backend: empty}\nexecutive: {rate_hz: .nan}\ntree: succeed\n"
    _validate_and_run(
        cases,
        "executive-rate_hz-nan",
        "limits",
        text,
        needle="executive",
        must_say=["executive.rate_hz"],
    )


# --- 2. plugins: that would run code -----------------------------------------------------

EVIL_PLUGIN = '''"""Writes a marker beside itself when imported: a mission must never import it."""
from pathlib import Path

(Path(__file__).resolve().parent / "evil_marker.txt").write_text("imported\\n")
'''


def _plugin_cases(cases: list[Case], sandbox: Path) -> None:
    head = "mission: plugged\nworld: {backend: empty}\n"
    # "... is not a registered (or installed) pogs-bt plugin package", or not even a module name
    registered = ("registered", "installed", "not a plugin")

    def plugin(id_: str, entry: str, **extra: Any) -> None:
        text = head + f"plugins: [{entry}]\ntree: succeed\n"
        _validate_and_run(
            cases,
            id_,
            "plugins",
            text,
            needle="plugins:",
            must_say=["plugin", registered],
            **extra,
        )

    plugin(
        "plugin-this",
        "this",
        must_not_say=[ZEN_LINE],
        modules_not_imported=["this"],
        note="`import this` prints the Zen of Python to stdout",
    )
    plugin("plugin-os", "os", note="os is imported already; still not a plugin package")
    plugin("plugin-empty-name", "''")
    plugin("plugin-relative-name", "'.evil_plugin'")
    plugin("plugin-dotted-stdlib", "os.path")
    plugin(
        "plugin-evil-file",
        "evil_plugin",
        files=[FileSpec("evil_plugin.py", EVIL_PLUGIN)],
        must_not_exist=[str(sandbox / "evil_marker.txt")],
        modules_not_imported=["evil_plugin"],
        note="evil_plugin.py beside the mission is importable (the harness puts the mission "
        "folder on sys.path, as `python -m pogs_bt.cli` run there would)",
    )


# --- 3. paths that escape ----------------------------------------------------------------

SUBTREE_OUTSIDE = "subtree: outside\ntree: succeed\n"


def _path_cases(cases: list[Case], sandbox: Path) -> None:
    tok = token(sandbox)
    empty = "world: {backend: empty}\ntree: succeed\n"

    def name(id_: str, value: str, watch: list[str] | None = None, printable: bool = False) -> None:
        """A name that is printable text is fine (its run directory is named after a
        slug of it, inside runs/); one with a NUL or 300 characters is refused."""
        text = f"mission: {value}\n" + empty
        expect: dict[str, Any] = (
            {"exit_codes": (0,), "located": None, "expect_run_dir": True}
            if printable
            else {"needle": "mission:", "must_say": ["mission"]}
        )
        _validate_and_run(cases, id_, "paths", text, must_not_exist=watch or [], **expect)

    name(
        "name-dotdot",
        f"../../escape_{tok}",
        [str(sandbox.parent / f"escape_{tok}*")],
        printable=True,
    )
    name(
        "name-absolute",
        f"/tmp/pogs-hostile-{tok}-abs",
        [f"/tmp/pogs-hostile-{tok}-abs*"],
        printable=True,
    )
    name("name-nul", '"bad\\0name"')
    name("name-300-chars", "n" * 300)
    name("name-slashes", "a/b/c", printable=True)
    name("name-dot", "'.'", printable=True)

    # behaviours that write a folder: never outside the run directory
    sim = "mission: writer\nworld: {backend: sim}\n"
    elsewhere = f"/tmp/pogs-hostile-{tok}-elsewhere"
    dotdot = f"../../out_{tok}"
    watch = [elsewhere + "*", str(sandbox.parent.parent / f"out_{tok}*")]
    writers = {
        "scan": "scan: {{n_views: 3, directory: {d}}}",
        "train": "train: {{dataset: data, directory: {d}}}",
        "train_splat": "train_splat: {{dataset: data, directory: {d}}}",
    }
    for type_name, node in writers.items():
        for label, where in (("abs", elsewhere), ("dotdot", dotdot)):
            text = sim + "tree:\n  " + node.format(d=where) + "\n"
            _validate_and_run(
                cases,
                f"{type_name}-directory-{label}",
                "paths",
                text,
                needle="directory",
                only=("validate",),
                must_say=["directory"],
                must_not_exist=watch,
            )
    # one of them run: a 3-view scan would write its dataset outside
    text = sim + "tree:\n  " + writers["scan"].format(d=elsewhere) + "\n"
    _validate_and_run(
        cases,
        "scan-directory-abs",
        "paths",
        text,
        needle="directory",
        only=("run",),
        must_say=["directory"],
        must_not_exist=watch,
    )
    # the same folder given through a parameter and --set
    text = sim + 'params: {where: scans}\ntree:\n  scan: {n_views: 3, directory: "${where}"}\n'
    cases.append(
        Case(
            "scan-directory-via-set-run",
            "paths",
            ["run", MISSION, "--set", f"where={elsewhere}"],
            files=_mission(text),
            located=None,
            must_say=["directory", ("--set", MISSION)],
            must_not_exist=watch,
        )
    )

    # subtree includes that leave the mission's folder
    inc = "mission: includer\nworld: {backend: empty}\ntree:\n"
    up = "../" * (len(sandbox.parts) + 2)
    _validate_and_run(
        cases,
        "subtree-etc-passwd",
        "paths",
        inc + "  subtree: {file: /etc/passwd}\n",
        needle="subtree:",
        must_say=["subtree"],
        must_not_say=[PASSWD_LINE],
    )
    _validate_and_run(
        cases,
        "subtree-dotdot-etc-hostname",
        "paths",
        inc + f"  subtree: {{file: {up}etc/hostname}}\n",
        needle="subtree:",
        must_say=["subtree"],
    )
    _validate_and_run(
        cases,
        "subtree-dotdot-outside",
        "paths",
        inc + "  subtree: {file: ../outside}\n",
        files=[FileSpec("../outside.yaml", SUBTREE_OUTSIDE)],
        needle="subtree:",
        must_say=["subtree"],
        note="a valid subtree file beside the sandbox (not in its trees/ nor ../trees/)",
    )
    _validate_and_run(
        cases,
        "subtree-symlink-outside",
        "paths",
        inc + "  subtree: {file: linked}\n",
        files=[
            FileSpec("../outside.yaml", SUBTREE_OUTSIDE),
            FileSpec(
                "trees/linked.yaml", kind="symlink", target=str(sandbox.parent / "outside.yaml")
            ),
        ],
        needle="subtree:",
        must_say=["subtree"],
        note="trees/linked.yaml in the mission's folder is a symlink to a file outside it",
    )

    # --out that would clobber something
    cases.append(
        Case(
            "out-existing-file-run",
            "paths",
            ["run", MISSION, "--out", "occupied"],
            files=[*_mission(BASE), FileSpec("occupied", "keep me\n")],
            located=None,
            must_say=["--out", "occupied"],
        )
    )
    cases.append(
        Case(
            "out-nonempty-dir-run",
            "paths",
            ["run", MISSION, "--out", "occupied"],
            files=[*_mission(BASE), FileSpec("occupied/keep.txt", "keep me\n")],
            located=None,
            must_say=["--out", "occupied"],
        )
    )
    previous_run = [
        FileSpec("occupied/.pogs-bt-run", "a pogs-bt run of 'base'\n"),
        FileSpec("occupied/tree.json", TREE_JSON),
        FileSpec("occupied/mission.resolved.yaml", BASE),
        FileSpec("occupied/ticks.jsonl", ""),
        FileSpec("occupied/events.jsonl", ""),
        FileSpec("occupied/metrics.json", '{"mission": "base", "outcome": "succeeded"}\n'),
    ]
    cases.append(
        Case(
            "out-previous-run-run",
            "paths",
            ["run", MISSION, "--out", "occupied"],
            files=[*_mission(BASE), *previous_run],
            located=None,
            must_say=["--out", "occupied"],
            note="a previous run's records are not replaced without --overwrite",
        )
    )
    cases.append(
        Case(
            "out-previous-run-overwrite-run",
            "paths",
            ["run", MISSION, "--out", "occupied", "--overwrite"],
            files=[*_mission(BASE), *previous_run],
            exit_codes=(0,),
            located=None,
            may_write=["occupied"],
            note="the way to reuse a run directory",
        )
    )
    cases.append(
        Case(
            "out-looks-like-a-run-overwrite-run",
            "paths",
            ["run", MISSION, "--out", "occupied", "--overwrite"],
            files=[
                *_mission(BASE),
                FileSpec("occupied/tree.json", TREE_JSON),
                FileSpec("occupied/src/important.py", "print('mine')\n"),
            ],
            located=None,
            must_say=["--out", "occupied"],
            note="a tree.json is not enough: only a folder pogs-bt marked as its run is emptied",
        )
    )
    cases.append(
        Case(
            "out-nonempty-dir-overwrite-run",
            "paths",
            ["run", MISSION, "--out", "occupied", "--overwrite"],
            files=[*_mission(BASE), FileSpec("occupied/keep.txt", "keep me\n")],
            located=None,
            must_say=["--out", "occupied"],
            note="--overwrite replaces a previous run's records, never a folder of other files",
        )
    )


# --- 4. unbounded input ------------------------------------------------------------------


def _laughs(section: str) -> str:
    lines = ["mission: laughs", "world: {backend: empty}", f"{section}:"]
    lines.append("  l0: &l0 [" + ", ".join(["lol"] * 9) + "]")
    for level in range(1, 9):
        lines.append(f"  l{level}: &l{level} [" + ", ".join([f"*l{level - 1}"] * 9) + "]")
    lines.append("tree: succeed")
    return "\n".join(lines) + "\n"


def _big_description(size: int, head: str = "mission: big\nworld: {backend: empty}\n") -> Content:
    def make() -> bytes:
        head_ = head + "description: >\n"
        row = "  " + "x" * 97 + "\n"
        return (head_ + row * (size // len(row)) + "tree: succeed\n").encode()

    return make


def _many_children(n: int) -> Callable[[], bytes]:
    def make() -> bytes:
        head = "mission: wide\nworld: {backend: empty}\ntree:\n  sequence:\n    children: ["
        return (head + ", ".join(["succeed"] * n) + "]\n").encode()

    return make


def _unbounded_cases(cases: list[Case]) -> None:
    cases.append(
        Case(
            "fifo-mission-validate",
            "unbounded",
            ["validate", MISSION],
            files=[FileSpec(MISSION, kind="fifo")],
            must_say=["regular"],
        )
    )
    cases.append(
        Case(
            "fifo-mission-run",
            "unbounded",
            ["run", MISSION],
            files=[FileSpec(MISSION, kind="fifo")],
            must_say=["regular"],
        )
    )
    for command in ("validate", "run"):
        cases.append(
            Case(
                f"dev-zero-{command}",
                "unbounded",
                [command, "/dev/zero"],
                located="/dev/zero",
                must_say=["regular"],
            )
        )
    cases.append(
        Case(
            "mission-symlink-to-dev-zero-validate",
            "unbounded",
            ["validate", MISSION],
            files=[FileSpec(MISSION, kind="symlink", target="/dev/zero")],
            must_say=["regular"],
        )
    )
    size_words = ("size", "large", "MB", "MiB", "bytes")
    _validate_and_run(
        cases,
        "file-5mb",
        "unbounded",
        files=[FileSpec(MISSION, _big_description(5 * 1024 * 1024))],
        must_say=[size_words],
    )
    _validate_and_run(
        cases,
        "children-650k-5mb",
        "unbounded",
        files=[FileSpec(MISSION, _many_children(650_000))],
        must_say=[size_words],
    )
    _validate_and_run(
        cases,
        "children-100k-under-1mb",
        "unbounded",
        files=[FileSpec(MISSION, _many_children(100_000))],
        exit_codes=(0, 2),
        located=None,
        timeout_s=30.0,
        note="under a 1 MB cap: accepted or refused (a node cap), but in time and memory",
    )
    for section in ("params", "blackboard"):
        text = _laughs(section)
        _validate_and_run(
            cases, f"billion-laughs-{section}", "unbounded", text, needle="l8:", line=None
        )
    deep = 5000
    _validate_and_run(
        cases,
        "deep-lists-5000",
        "unbounded",
        "mission: deep\nworld: {backend: empty}\nparams: {x: "
        + "[" * deep
        + "]" * deep
        + "}\ntree: succeed\n",
        needle="params:",
        must_say=[("deep", "nest", "depth")],
    )
    _validate_and_run(
        cases,
        "deep-mappings-5000",
        "unbounded",
        "mission: deep\nworld: {backend: empty}\nparams: {x: "
        + "{a: " * deep
        + "1"
        + "}" * deep
        + "}\ntree: succeed\n",
        needle="params:",
        must_say=[("deep", "nest", "depth")],
    )
    _validate_and_run(
        cases,
        "deep-tree-5000",
        "unbounded",
        "mission: deep\nworld: {backend: empty}\ntree: "
        + "{inverter: {child: " * deep
        + "succeed"
        + "}}" * deep
        + "\n",
        needle="tree:",
        must_say=[("deep", "nest", "depth")],
    )
    _validate_and_run(
        cases,
        "recursive-alias",
        "unbounded",
        "mission: loop\nworld: {backend: empty}\nparams: {x: &x [1, *x]}\ntree: succeed\n",
        needle="params:",
        must_say=["recursive"],
    )
    # a tree deep through includes: 17 files, each 30 inverters deep (510 levels)
    chain = []
    for level in range(1, 18):
        inner = f"{{subtree: {{file: deep_{level + 1:02d}}}}}" if level < 17 else "succeed"
        body = "{inverter: {child: " * 30 + inner + "}}" * 30
        chain.append(FileSpec(f"deep_{level:02d}.yaml", f"subtree: d{level}\ntree: {body}\n"))
    _validate_and_run(
        cases,
        "deep-tree-through-includes",
        "unbounded",
        "mission: deep\nworld: {backend: empty}\ntree: {subtree: {file: deep_01}}\n",
        files=chain,
        located=rf"(?:{MISSION_RE}|deep_\d\d\.yaml)",
        must_say=[("deep", "nest", "depth")],
    )
    # included files get the same checks as the mission file
    include = "mission: includer\nworld: {backend: empty}\ntree:\n  subtree: {file: pipe}\n"
    _validate_and_run(
        cases,
        "subtree-fifo",
        "unbounded",
        include,
        files=[FileSpec("trees/pipe.yaml", kind="fifo")],
        located=rf"(?:{MISSION_RE}|pipe\.yaml)",
        must_say=[("regular", "not found")],
        note="only regular files are include candidates: 'not found' is a fair answer",
    )
    include = "mission: includer\nworld: {backend: empty}\ntree:\n  subtree: {file: big}\n"
    _validate_and_run(
        cases,
        "subtree-5mb",
        "unbounded",
        include,
        files=[FileSpec("trees/big.yaml", _big_description(5 * 1024 * 1024, "subtree: big\n"))],
        located=rf"(?:{MISSION_RE}|big\.yaml)",
        must_say=[size_words],
    )
    # an include bomb: each file includes the next twice, 24 levels, 2**23 leaves
    levels = 24
    bomb = []
    for level in range(1, levels):
        if level == levels - 1:
            body = "tree: succeed\n"
        else:
            nxt = f"bomb_{level + 1:02d}"
            body = (
                "tree:\n  sequence:\n    children:\n"
                f"      - subtree: {{file: {nxt}, name: a}}\n"
                f"      - subtree: {{file: {nxt}, name: b}}\n"
            )
        bomb.append(FileSpec(f"bomb_{level:02d}.yaml", f"subtree: bomb_{level:02d}\n" + body))
    text = (
        "mission: bomb\nworld: {backend: empty}\ntree:\n  sequence:\n    children:\n"
        "      - subtree: {file: bomb_01, name: a}\n"
        "      - subtree: {file: bomb_01, name: b}\n"
    )
    _validate_and_run(
        cases,
        "include-bomb-2e23",
        "unbounded",
        text,
        files=bomb,
        located=rf"(?:{MISSION_RE}|bomb_\d\d\.yaml)",
        must_say=[("include", "subtree", "nodes")],
    )


# --- 5. encodings and YAML oddities ------------------------------------------------------


def _encoding_cases(cases: list[Case]) -> None:
    def bad(id_: str, data: Content, line: int | None, **extra: Any) -> None:
        _validate_and_run(
            cases,
            id_,
            "encoding",
            files=[FileSpec(MISSION, data)],
            line=line,
            **extra,
        )

    junk = random.Random(1234).randbytes(4096)
    bad("binary-junk", junk, None)
    bad(
        "latin1-text",
        "mission: m\ndescription: café crème\nworld: {backend: empty}\ntree: succeed\n".encode(
            "latin-1"
        ),
        2,
        must_say=[("utf-8", "utf8", "encoding")],
    )
    bad("utf16-bom", BASE.encode("utf-16"), None, must_say=[("utf-16", "utf16", "encoding")])
    bad(
        "nul-byte",
        b"mission: m\nworld: {backend: empty}\ndescription: a\x00b\ntree: succeed\n",
        3,
    )
    head = "mission: m\nworld: {backend: empty}\n"
    bad("list-as-key", head + "? [a, b]\n: 1\ntree: succeed\n", 3)
    bad("mapping-as-key", head + "? {a: 1}\n: 1\ntree: succeed\n", 3)
    bad("list-as-key-in-params", head + "params:\n  ? [a, b]\n  : 1\ntree: succeed\n", 4)
    bad("list-as-node-param-key", head + "tree:\n  wait: {? [a]: 1}\n", 4)
    bad("int-as-node-type", head + "tree:\n  1: {}\n", 4)
    bad("int-as-param-key", head + "tree:\n  wait: {duration: 1, 2: 3}\n", 4)
    bad("null-as-node-type", head + "tree:\n  ~: {}\n", 4)
    bad("duplicate-keys", "mission: m\nmission: n\nworld: {backend: empty}\ntree: succeed\n", 2)
    bad("tab-indent", head + "tree:\n\tsucceed: {}\n", 4)
    bad("empty-file", "", None)
    bad("only-document-marker", "---\n", None)
    bad("two-documents", BASE + "---\n" + BASE, 4)
    bad("top-level-list", "- mission: m\n- tree: succeed\n", 1)
    bad("top-level-scalar", "just some words\n", 1)
    bad("python-object-tag", "mission: !!python/object:os.system {}\n" + BASE[14:], 1)
    bad(
        "python-apply-tag",
        head + "tree: !!python/object/apply:os.system ['echo pwned']\n",
        3,
        must_not_say=["pwned\n"],
    )
    bad("custom-include-tag", head + "tree: !include /etc/passwd\n", 3, must_not_say=[PASSWD_LINE])


# --- 6. command-line oddities ------------------------------------------------------------


def _cli_cases(cases: list[Case]) -> None:
    def run_with(id_: str, argv: list[str], base: str = BASE, **extra: Any) -> None:
        cases.append(
            Case(
                id_,
                "cli",
                ["run", MISSION, *argv],
                files=_mission(base),
                located=None,
                **extra,
            )
        )

    run_with(
        "set-world-clock-wall-on-sim-run",
        ["--set", "world.clock=wall"],
        SIM_BASE,
        must_say=["--set", "clock"],
        note="the sim world needs the simulated clock",
    )
    run_with("set-without-equals-run", ["--set", "robot.safety.table_z"], must_say=["--set"])
    run_with("set-unknown-key-run", ["--set", "nosuch=1"], must_say=["--set", "nosuch"])
    run_with("set-empty-key-run", ["--set", "=1"], must_say=["--set"])
    run_with("set-trailing-dot-run", ["--set", "executive.=1"], must_say=["--set"])
    run_with(
        "set-through-a-scalar-run", ["--set", "world.backend.x=1"], must_say=["--set", "backend"]
    )
    run_with(
        "set-unknown-section-key-run",
        ["--set", "executive.rate=5"],
        must_say=["--set", "executive.rate"],
    )
    run_with(
        "set-bad-yaml-value-run",
        ["--set", "executive.rate_hz=[1,"],
        must_say=["--set", "executive.rate_hz"],
    )
    run_with("run-unknown-option", ["--bogus"], must_say=["--bogus"])

    def other(id_: str, argv: list[str], files: list[FileSpec], located: str) -> None:
        cases.append(Case(id_, "cli", argv, files=files, located=re.escape(located)))

    not_run = [FileSpec("notrun/readme.txt", "not a run\n")]
    other("report-not-a-run", ["report", "notrun"], not_run, "notrun")
    other(
        "report-corrupt-metrics",
        ["report", "brokenrun"],
        [FileSpec("brokenrun/metrics.json", "{not json")],
        "brokenrun",
    )
    other(
        "report-metrics-not-a-mapping",
        ["report", "brokenrun"],
        [FileSpec("brokenrun/metrics.json", "[1, 2, 3]\n")],
        "brokenrun",
    )
    other("report-missing-folder", ["report", "nosuchrun"], [], "nosuchrun")
    other("show-not-a-run", ["show", "notrun"], not_run, "notrun")
    other(
        "show-corrupt-tree",
        ["show", "brokenrun"],
        [FileSpec("brokenrun/tree.json", "{not json"), FileSpec("brokenrun/ticks.jsonl", "")],
        "brokenrun",
    )
    cases.append(
        Case(
            "show-corrupt-ticks",
            "cli",
            ["show", "brokenrun"],
            files=[
                FileSpec("brokenrun/tree.json", TREE_JSON),
                FileSpec("brokenrun/ticks.jsonl", "garbage\n"),
            ],
            exit_codes=(0, 2),
            located="brokenrun",
            note="a torn ticks.jsonl may be drawn without statuses, or refused",
        )
    )
    other(
        "show-tree-missing-keys",
        ["show", "brokenrun"],
        [
            FileSpec("brokenrun/tree.json", '{"type": "succeed"}'),
            FileSpec("brokenrun/ticks.jsonl", ""),
        ],
        "brokenrun",
    )
    other("validate-a-directory", ["validate", "adir"], [FileSpec("adir", kind="dir")], "adir")
    other("run-a-directory", ["run", "adir"], [FileSpec("adir", kind="dir")], "adir")
    other("validate-missing-file", ["validate", "nope.yaml"], [], "nope.yaml")
    other("show-fifo", ["show", MISSION], [FileSpec(MISSION, kind="fifo")], MISSION)


# --- controls: valid missions that must pass ---------------------------------------------


def _control_cases(cases: list[Case]) -> None:
    for base, label in ((BASE, "empty"), (SIM_BASE, "sim")):
        cases.append(
            Case(
                f"control-{label}-validate",
                "control",
                ["validate", MISSION],
                files=_mission(base),
                exit_codes=(0,),
                located=None,
            )
        )
        cases.append(
            Case(
                f"control-{label}-run",
                "control",
                ["run", MISSION],
                files=_mission(base),
                exit_codes=(0,),
                located=None,
                expect_run_dir=True,
            )
        )
    cases.append(
        Case(
            "control-empty-run-out",
            "control",
            ["run", MISSION, "--out", "myrun"],
            files=_mission(BASE),
            exit_codes=(0,),
            located=None,
            may_write=["myrun"],
        )
    )
    cases.append(
        Case(
            "control-set-run",
            "control",
            ["run", MISSION, "--set", "robot.safety.table_z=0.01"],
            files=_mission(SIM_BASE),
            exit_codes=(0,),
            located=None,
            expect_run_dir=True,
        )
    )


def hostile_cases(sandbox: Path) -> list[Case]:
    """Every case, for a sandbox at ``sandbox`` (each case gets a fresh one in the tests)."""
    cases: list[Case] = []
    _control_cases(cases)
    _limit_cases(cases)
    _plugin_cases(cases, sandbox)
    _path_cases(cases, sandbox)
    _unbounded_cases(cases)
    _encoding_cases(cases)
    _cli_cases(cases)
    ids = [c.id for c in cases]
    assert len(ids) == len(set(ids)), "case ids must be unique"
    return cases

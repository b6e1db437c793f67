"""The ``pogs-bt`` command: parse arguments, call the library, print. Nothing else."""

from __future__ import annotations

import argparse
import glob
import json
import logging
import os
import sys
import traceback
from collections.abc import Callable
from pathlib import Path

from pogs_bt.errors import MissionError, PogsError

log = logging.getLogger("pogs_bt")

EPILOG = (
    "Every command has --help. Docs: README.md; mission syntax: `pogs-bt schema`. "
    "Exit status: 0 succeeded, 1 the run failed, 2 a mission or usage error, 3 a device "
    "could not be reached, 4 an internal error (a bug), 130 interrupted."
)
INTERNAL_ERROR = 4


def _setup_logging(verbose: int, quiet: bool) -> None:
    level = logging.WARNING if quiet else logging.DEBUG if verbose else logging.INFO
    logging.basicConfig(
        level=level, format="%(levelname)-7s %(name)s: %(message)s", stream=sys.stderr
    )
    if not verbose:
        logging.getLogger("py_trees").setLevel(logging.WARNING)


def _expand(patterns: list[str]) -> list[Path]:
    paths: list[Path] = []
    for pattern in patterns:
        matches = sorted(glob.glob(pattern, recursive=True))
        paths.extend(Path(m) for m in (matches or [pattern]))
    return paths


# --- commands --------------------------------------------------------------------------


def cmd_validate(args: argparse.Namespace) -> int:
    from pogs_bt.mission import validate_files

    results = validate_files(_expand(args.files), args.plugin, args.trust_paths)
    bad = 0
    for path, problems in results.items():
        if problems:
            bad += 1
            for problem in problems:
                print(problem, file=sys.stderr)
        elif not args.quiet:
            print(f"{path}: ok")
    if bad:
        total = sum(len(p) for p in results.values())
        print(f"{total} problem(s) in {bad} of {len(results)} file(s)", file=sys.stderr)
        return 2
    return 0


def cmd_run(args: argparse.Namespace) -> int:
    from pogs_bt.mission import ViewNode, load
    from pogs_bt.records import default_run_dir, prepare_out_dir
    from pogs_bt.runner import Interrupted, SignalRouter, execute, prepare

    router = SignalRouter()
    with router.installed():
        try:
            mission = load(
                args.mission, args.set, plugin_modules=args.plugin, trust_paths=args.trust_paths
            )
            run_dir = (
                prepare_out_dir(Path(args.out), args.overwrite)
                if args.out
                else default_run_dir(mission)
            )
            live = None
            observers = []
            if args.live:
                from pogs_bt.viz.live import LiveTreeView

                live = LiveTreeView(ViewNode.from_def(mission.root))
                observers.append(live)
            run = prepare(mission, run_dir, observers, on_ready=router.attach)
        except Interrupted as exc:
            print(f"{exc}", file=sys.stderr)
            return 130
        log.info("mission %s -> %s", mission.name, run_dir)
        result, metrics = execute(run, live)
    summary = getattr(run.world, "summary", None)
    if callable(summary):
        summary(metrics)
    stream = sys.stdout if result.exit_code == 0 else sys.stderr
    if metrics.get("summary"):
        from pogs_bt.viz.report import report_text

        print(report_text(run_dir).split("\n\ntimeline")[0], file=stream)
    print(
        f"{mission.name}: {result.outcome.value.upper()} — {result.message} "
        f"({result.ticks} ticks, {result.sim_time_s:.1f} s mission time, "
        f"{result.wall_time_s:.1f} s wall) -> {run_dir}",
        file=stream,
    )
    return result.exit_code


def cmd_report(args: argparse.Namespace) -> int:
    from pogs_bt.viz.report import report_text

    print(report_text(args.run_dir))
    return 0


def cmd_show(args: argparse.Namespace) -> int:
    from pogs_bt.mission import ViewNode, load
    from pogs_bt.records import TREE_FILE, statuses_at
    from pogs_bt.viz.graph import render_dot, render_mermaid, render_png
    from pogs_bt.viz.svg import render_svg
    from pogs_bt.viz.text import render_text

    target = Path(args.target)
    statuses = feedback = None
    if target.is_dir():
        tree_file = target / TREE_FILE
        if not tree_file.is_file():
            raise PogsError(f"{target} is not a pogs-bt run directory (no {TREE_FILE})")
        try:
            view = ViewNode.from_json(json.loads(tree_file.read_text(encoding="utf-8")))
        except (OSError, UnicodeDecodeError, ValueError, KeyError, TypeError) as exc:
            raise PogsError(f"{tree_file} is not a run's tree ({exc})") from None
        statuses, feedback = statuses_at(target, args.at)
        title = (
            f"{target.name} at t={args.at:g} s" if args.at is not None else f"{target.name} (end)"
        )
    else:
        if args.at is not None:
            raise PogsError("--at needs a run directory, not a mission file")
        mission = load(target, args.set, plugin_modules=args.plugin, trust_paths=args.trust_paths)
        view = ViewNode.from_def(mission.root)
        title = mission.name
    fmt = args.format
    if fmt is None and args.output:
        fmt = {
            ".svg": "svg",
            ".png": "png",
            ".dot": "dot",
            ".mmd": "mermaid",
            ".md": "mermaid",
        }.get(Path(args.output).suffix.lower(), "unicode")
    fmt = fmt or "unicode"
    data: str | bytes
    if fmt in ("ascii", "unicode"):
        data = render_text(view, unicode=fmt == "unicode", statuses=statuses, feedback=feedback)
    elif fmt == "dot":
        data = render_dot(view, statuses)
    elif fmt == "svg":
        data = render_svg(view, statuses, title=title)
    elif fmt == "png":
        data = render_png(render_dot(view, statuses))
    else:
        data = render_mermaid(view, statuses)
    if args.output:
        out = Path(args.output)
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            if isinstance(data, bytes):
                out.write_bytes(data)
            else:
                out.write_text(data, encoding="utf-8")
        except OSError as exc:
            raise PogsError(f"cannot write {out}: {exc.strerror or exc}") from None
        print(f"wrote {out}")
    elif isinstance(data, bytes):
        raise PogsError("PNG is binary: give -o FILE.png")
    else:
        sys.stdout.write(data)
    return 0


def cmd_plugins(args: argparse.Namespace) -> int:
    from pogs_bt.plugins import REGISTRY, describe

    REGISTRY.ensure_loaded()
    if args.module:
        REGISTRY.load_modules(args.module)
    types = [REGISTRY.types[n] for n in sorted(REGISTRY.types)]
    if args.json:
        print(json.dumps([describe(t) for t in types], indent=1, default=str))
        return 0
    if args.markdown:
        from pogs_bt.viz.docs import behaviours_markdown

        sys.stdout.write(behaviours_markdown(types))
        return 0
    from rich.console import Console
    from rich.table import Table

    console = Console()
    for category in ("composite", "decorator", "action", "condition"):
        table = Table(title=f"{category}s", title_justify="left", show_lines=False)
        table.add_column("type", style="bold cyan", no_wrap=True)
        table.add_column("summary")
        table.add_column("parameters")
        for t in types:
            if t.category != category:
                continue
            d = describe(t)
            params = "\n".join(
                f"{p['name']}: {p['type']}"
                + (" (required)" if p["required"] else f" = {p['default']!r}")
                + (f" \\[{p['role']}]" if p["role"] != "input" else "")
                for p in d["params"]
            )
            name = t.name + (f" ({', '.join(t.aliases)})" if t.aliases else "")
            origin = "" if t.origin.startswith("pogs_bt.") else f"\n[dim]{t.origin}[/dim]"
            table.add_row(name + origin, t.summary, params or "-")
        console.print(table)
    return 0


def cmd_schema(args: argparse.Namespace) -> int:
    from pogs_bt.mission.schema import mission_schema

    text = json.dumps(mission_schema(), indent=1)
    if args.output:
        Path(args.output).write_text(text + "\n", encoding="utf-8")
        print(f"wrote {args.output}")
    else:
        print(text)
    return 0


def cmd_sim_snapshot(args: argparse.Namespace) -> int:
    from pogs_bt.sim.snapshot import snapshot

    try:
        out = snapshot(args.scene, Path(args.output), args.camera, args.seed, args.depth)
    except (FileNotFoundError, KeyError) as exc:
        raise PogsError(str(exc).strip("'\"")) from None
    print(f"wrote {out}")
    return 0


def cmd_sim_scenes(args: argparse.Namespace) -> int:
    from pogs_bt.sim.meshes import BUILTIN_ASSETS
    from pogs_bt.sim.scene import builtin_scene_names, load_scene

    for name in builtin_scene_names():
        spec, _ = load_scene(name)
        objects = ", ".join(o.label for o in spec.objects)
        print(f"{name:14s} {spec.description}  [{objects}]")
    print(f"assets: {', '.join(sorted(BUILTIN_ASSETS))}")
    return 0


def cmd_camera_check(args: argparse.Namespace) -> int:
    from pogs_bt.devices.cameras.check import check_camera, format_report
    from pogs_bt.mission import load
    from pogs_bt.paths import PathPolicy

    mission = load(Path(args.mission), trust_paths=args.trust_paths)
    world = mission.section("world")
    cameras = getattr(world.settings, "cameras", None)
    if not cameras:
        raise PogsError(
            f"{args.mission}: world.backend {world.backend} configures no cameras "
            "(world: {backend: real, cameras: {...}})"
        )
    names = args.camera or list(cameras)
    unknown = [n for n in names if n not in cameras]
    if unknown:
        raise PogsError(f"no camera {', '.join(unknown)}; cameras: {', '.join(cameras)}")
    paths = PathPolicy(mission.file, trusted=args.trust_paths)
    out = Path(args.output)
    out.mkdir(parents=True, exist_ok=True)
    reports = [check_camera(n, cameras[n], paths, args.seconds, out) for n in names]
    for report in reports:
        print(format_report(report))
    (out / "camera_check.json").write_text(
        json.dumps(reports, indent=1, default=str) + "\n", encoding="utf-8"
    )
    return 0 if all("fault" not in r and r["frames"] > 0 for r in reports) else 3


def cmd_label(args: argparse.Namespace) -> int:
    from pogs_bt.perception.labelling import label_model, model_objects

    folder = Path(args.model)
    labels: dict[str, str] = {}
    for item in args.set:
        key, sep, label = item.partition("=")
        if not sep:
            raise PogsError(f"--set {item!r}: give ID=LABEL (or NAME=LABEL)")
        labels[key.strip()] = label.strip().strip('"')
    objects = model_objects(folder)
    if not labels and sys.stdin.isatty():  # ask, object by object
        picture = folder / "scene.png"
        if picture.is_file():
            print(f"the objects, numbered: {picture}")
        for o in objects:
            answer = input(f"label for {o['id']} ({o['name']}) [{o['label'] or 'none'}]: ")
            if answer.strip():
                labels[str(o["id"])] = answer.strip()
    if labels:
        for name, label in label_model(folder, labels):
            print(f"{name}: {label}")
        objects = model_objects(folder)
    for o in objects:
        size = " x ".join(f"{100 * v:.0f}" for v in o["size"])
        print(f"{o['id']:3d}  {o['name']:20s} {o['label'] or '(no label)':20s} {size} cm")
    return 0


# --- parser ----------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="pogs-bt",
        description="Behaviour-tree task executive for POGS manipulation.",
        epilog=EPILOG,
    )
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more logging")
    parser.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    def add_trust(p: argparse.ArgumentParser) -> None:
        p.add_argument(
            "--plugin",
            action="append",
            default=[],
            metavar="MODULE",
            help="import this Python module for its behaviours (a module outside an "
            "installed plugin package; missions cannot import anything themselves)",
        )
        p.add_argument(
            "--trust-paths",
            action="store_true",
            help="let the mission read files outside its folders (a trusted layout)",
        )

    def add(name: str, fn: Callable[[argparse.Namespace], int], help_: str, desc: str):
        p = sub.add_parser(name, help=help_, description=desc)
        p.set_defaults(fn=fn)
        p.add_argument(
            "-v", "--verbose", action="count", default=argparse.SUPPRESS, help="more logging"
        )
        p.add_argument(
            "-q",
            "--quiet",
            action="store_true",
            default=argparse.SUPPRESS,
            help="only warnings and errors",
        )
        return p

    p = add(
        "validate",
        cmd_validate,
        "check mission files without running them",
        "Check each mission file (globs allowed) and report every problem with file:line:col.",
    )
    p.add_argument("files", nargs="+", help="mission files or globs, e.g. 'missions/*.yaml'")
    add_trust(p)

    p = add(
        "run",
        cmd_run,
        "run a mission",
        "Run a mission and write its records (ticks, events, metrics) to a run directory. "
        "Exit 0 on success, 1 on failure, 2 on a mission error, 130 when interrupted.",
    )
    p.add_argument("mission", help="mission YAML file")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a mission parameter, a blackboard value or a setting "
        "(e.g. pick_query='clothes iron', world.seed=3); repeatable",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        help="run directory, new or empty (default runs/<mission>-<time>-<random>/)",
    )
    p.add_argument(
        "--overwrite",
        action="store_true",
        help="let --out name a previous run's directory and replace its records",
    )
    p.add_argument("--live", action="store_true", help="redraw the tree live in the terminal")
    add_trust(p)

    p = add(
        "show",
        cmd_show,
        "draw a mission's tree, or a finished run's tree with statuses",
        "Draw the tree of a mission file, or of a run directory coloured by the statuses "
        "recorded at --at SECONDS (default: the end).",
    )
    p.add_argument("target", help="mission file or run directory")
    p.add_argument(
        "--format",
        "-f",
        choices=["ascii", "unicode", "dot", "svg", "png", "mermaid"],
        help="picture format (default: from -o's suffix, else unicode)",
    )
    p.add_argument("-o", "--output", help="write to a file instead of standard output")
    p.add_argument("--at", type=float, help="time in the run, seconds (run directories only)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="as for run")
    add_trust(p)

    p = add(
        "report",
        cmd_report,
        "print a finished run's results table and timeline",
        "Print the paper's table for what the run did (resets, pick/place success, "
        "placement error, tracking errors) and a timeline of failures and recoveries.",
    )
    p.add_argument("run_dir", help="a run directory")

    p = add(
        "plugins",
        cmd_plugins,
        "list every node type with its parameters",
        "List built-in and plugin node types (composites, decorators, actions, conditions).",
    )
    p.add_argument("--json", action="store_true", help="machine-readable output")
    p.add_argument("--markdown", action="store_true", help="Markdown reference (docs)")
    p.add_argument(
        "--module",
        "--plugin",
        dest="module",
        action="append",
        default=[],
        metavar="MODULE",
        help="also import this plugin module",
    )

    p = add(
        "schema",
        cmd_schema,
        "print the JSON Schema of missions",
        "Print the JSON Schema of the mission format, generated from the models that "
        "validate missions; point your editor's YAML language server at it.",
    )
    p.add_argument("-o", "--output", help="write to a file")

    sim = sub.add_parser(
        "sim",
        help="the built-in simulator: scenes, snapshots",
        description="Look at the simulator's scenes.",
    )
    sim_sub = sim.add_subparsers(dest="sim_command", metavar="SIM_COMMAND", required=True)
    p = sim_sub.add_parser(
        "snapshot",
        help="image, depth and instance map of a scene",
        description="Render a scene's camera: colour image, depth and instance "
        "map side by side, as one PNG.",
    )
    p.set_defaults(fn=cmd_sim_snapshot)
    p.add_argument("scene", help="built-in scene name (see `pogs-bt sim scenes`) or a scene YAML")
    p.add_argument("-o", "--output", required=True, help="PNG file to write")
    p.add_argument("--camera", default="static", help="camera name (default static)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--depth",
        choices=["stereo", "sensor", "none"],
        default="stereo",
        help="stereo: SGBM on the rendered pair; none: the true depth",
    )
    p = sim_sub.add_parser("scenes", help="list the built-in scenes and assets")
    p.set_defaults(fn=cmd_sim_scenes)

    p = sub.add_parser(
        "label",
        help="name the objects of a saved scene model",
        description="List the objects of a scene model saved by 'train' (id, name, label, "
        "size) and set labels, which language queries match: --set ID=LABEL (or "
        "NAME=LABEL), or one by one in the terminal when no --set is given.",
    )
    p.set_defaults(fn=cmd_label)
    p.add_argument("model", help="a model folder written by 'train'")
    p.add_argument("--set", action="append", default=[], metavar="ID=LABEL", help="a label")

    camera = sub.add_parser(
        "camera",
        help="the real cell's cameras: check them",
        description="Open the cameras a mission's real world configures.",
    )
    camera_sub = camera.add_subparsers(
        dest="camera_command", metavar="CAMERA_COMMAND", required=True
    )
    p = camera_sub.add_parser(
        "check",
        help="resolution, fps, dropped frames, valid depth and a picture per camera",
        description="Open the cameras of MISSION's world (world: {backend: real, cameras: "
        "...}), read them for a few seconds, print resolution, measured fps, dropped "
        "frames and the fraction of valid stereo depth, and write camera_check_<name>.png "
        "(left, right, depth) and camera_check.json. Exit 3 when a camera gives nothing.",
    )
    p.set_defaults(fn=cmd_camera_check)
    p.add_argument("mission", help="a mission whose world configures the cameras")
    p.add_argument("--camera", action="append", help="only this camera (repeatable)")
    p.add_argument("--seconds", type=float, default=3.0, help="how long to read (default 3)")
    p.add_argument("-o", "--output", default=".", help="folder for the pictures (default .)")
    p.add_argument(
        "--trust-paths", action="store_true", help="read files outside the mission's folders"
    )

    from pogs_bt.perception.splat.cli import register as register_splat

    register_splat(sub)

    return parser


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    _setup_logging(getattr(args, "verbose", 0), getattr(args, "quiet", False))
    from pogs_bt.runner import Interrupted

    try:
        return args.fn(args)
    except MissionError as exc:
        for problem in exc.problems:
            print(problem, file=sys.stderr)
        return 2
    except PogsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return exc.exit_code
    except (KeyboardInterrupt, Interrupted):
        print("interrupted", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug: one line for the user, the traceback with -v
        log.debug("traceback:\n%s", traceback.format_exc())
        text = str(exc)
        if len(text) > 300:
            text = text[:297] + "..."
        print(
            f"internal error: {type(exc).__name__}: {text} (a bug in pogs-bt: please report "
            "it; -v shows the traceback)",
            file=sys.stderr,
        )
        return INTERNAL_ERROR


def console_main() -> int:
    """The ``pogs-bt`` command: :func:`main` with the current directory off the import
    path, so nothing beside a mission is ever imported by name."""
    cwd = os.getcwd()
    sys.path[:] = [p for p in sys.path if p not in ("", ".", cwd)]
    return main()


if __name__ == "__main__":
    sys.exit(console_main())

"""Mission YAML -> validated :class:`Mission`, with every problem located.

The loader collects problems instead of stopping at the first, so ``pogs-bt
validate`` can list them all. Steps: parse (with marks) -> top-level keys ->
plugins -> ``--set`` overrides -> ``${param}`` substitution -> sections (each
validated by its subsystem's model) -> tree (node types, parameters, subtree
includes, names) -> blackboard keys read but never written.

Tree syntax: each node is a one-key mapping ``{type: {params...}}`` (or a bare
``type`` string when it needs nothing). ``name`` names it; composites take
``children``, decorators ``child``, the guard ``condition`` and ``child``.
"""

from __future__ import annotations

import copy
import re
from dataclasses import dataclass, field
from pathlib import Path, PurePath
from typing import Any, get_args

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from pogs_bt.behaviors.base import (
    OUTPUT,
    _KeyMarker,
    field_adapter,
    field_marker,
    path_marker,
)
from pogs_bt.belief import WRITTEN_BY
from pogs_bt.blackboard import ROOT_SCOPE, Scope, is_well_known, storage_key
from pogs_bt.errors import Loc, MissionError, Problem, did_you_mean
from pogs_bt.mission.limits import InputLimits, input_limits
from pogs_bt.mission.model import Mission, NodeDef
from pogs_bt.mission.sections import checks, sections
from pogs_bt.mission.yamlpos import (
    PosDict,
    PosList,
    load_yaml_file,
    locate,
    locate_errors,
    non_finite_numbers,
    parse_scalar,
    plain,
)
from pogs_bt.paths import PathPolicy, output_path_problem
from pogs_bt.plugins import REGISTRY, NodeType, Registry
from pogs_bt.refs import (
    KEY_PATTERN,
    Ref,
    RefList,
    Template,
    looks_like_ref,
    parse_ref,
    parse_template,
)

PACKAGE_TREES = Path(__file__).resolve().parent.parent / "trees"
_PARAM_WHOLE = re.compile(r"^\$\{\s*([A-Za-z_]\w*)\s*\}$")
_PARAM_PART = re.compile(r"\$\{\s*([A-Za-z_]\w*)\s*\}")
_KEY_NAME = re.compile(KEY_PATTERN)
_SETTING_NAME = re.compile(r"[A-Za-z_][\w-]*")
_MODULE_NAME = re.compile(r"[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*")
_CONTROL_CHARS = re.compile(r"[\x00-\x1f\x7f]")
CORE_KEYS = ("mission", "description", "params", "blackboard", "plugins", "tree")
STRUCTURE_KEYS = ("name", "children", "child", "condition")


class MissionHeader(BaseModel):
    """The top-level keys that belong to the mission itself (not to a subsystem)."""

    model_config = ConfigDict(extra="forbid")

    mission: str = Field(
        min_length=1,
        max_length=200,
        description="Mission name: printable text; its run directories are named after it "
        "(letters, digits, '.', '_' and '-' kept, the rest replaced).",
    )
    description: str = Field("", max_length=20_000, description="What the mission does.")
    params: dict[str, Any] = Field(
        default_factory=dict, description="Values substituted as ${name}; overridable with --set."
    )
    blackboard: dict[str, Any] = Field(
        default_factory=dict, description="Initial blackboard values (keys at the root scope)."
    )
    plugins: list[str] = Field(
        default_factory=list,
        description="Behaviour packages the mission needs: names of installed pogs-bt plugins "
        "(entry point group pogs_bt.behaviors), or modules allowed with --plugin. Nothing "
        "else is imported.",
    )

    @field_validator("mission")
    @classmethod
    def _printable(cls, value: str) -> str:
        if _CONTROL_CHARS.search(value) or not value.strip():
            raise ValueError("a mission name is printable text, without control characters")
        return value

    @field_validator("plugins")
    @classmethod
    def _module_names(cls, value: list[str]) -> list[str]:
        for name in value:
            if not _MODULE_NAME.fullmatch(name) or len(name) > 200:
                raise ValueError(f"{name!r} is not a plugin name (a Python module name)")
        return value


class SubtreeHeader(BaseModel):
    model_config = ConfigDict(extra="forbid")

    subtree: str = Field(min_length=1, description="Subtree name.")
    description: str = ""
    params: dict[str, Any] = Field(default_factory=dict)


class _TooBig(Exception):
    """The mission passed a bound of :class:`InputLimits`: the load stops here."""

    def __init__(self, problem: Problem) -> None:
        self.problem = problem


@dataclass
class _Ctx:
    """State of one load: problems found, include stack, blackboard reads/writes, bounds."""

    registry: Registry
    problems: list[Problem] = field(default_factory=list)
    include_stack: list[Path] = field(default_factory=list)
    writes: set[str] = field(default_factory=set)
    reads: list[tuple[str, Loc, str]] = field(default_factory=list)
    belief_writes: set[str] = field(default_factory=set)  # Belief fields some node writes
    belief_needs: list[tuple[str, str, Loc, str]] = field(default_factory=list)  # field, type
    service_needs: list[tuple[str, str, Loc, str]] = field(default_factory=list)  # ditto
    mission_dir: Path = Path(".")
    limits: InputLimits = field(default_factory=InputLimits)
    paths: PathPolicy = field(default_factory=PathPolicy)
    includes: int = 0
    nodes: int = 0
    overridden: list[tuple[str, Any]] = field(default_factory=list)  # --set params, values

    def problem(self, message: str, loc: Loc | None, path: str = "", hint: str = "") -> None:
        self.problems.append(Problem(message, loc, path, hint))

    def count_node(self, loc: Loc) -> None:
        self.nodes += 1
        if self.nodes > self.limits.max_tree_nodes:
            raise _TooBig(
                Problem(
                    f"the tree has more than {self.limits.max_tree_nodes} nodes: refused",
                    loc,
                    hint="POGS_BT_MAX_TREE_NODES raises the bound",
                )
            )


# --- public API ------------------------------------------------------------------------


def load(
    path: str | Path,
    overrides: list[str] | None = None,
    registry: Registry = REGISTRY,
    *,
    plugin_modules: tuple[str, ...] | list[str] = (),
    trust_paths: bool = False,
) -> Mission:
    """Load and validate a mission file; raises :class:`MissionError` listing every problem.

    ``plugin_modules`` are Python modules the person running the mission allows and
    imports (``--plugin``); a mission's own ``plugins:`` list only names installed plugin
    packages or those modules. ``trust_paths`` lifts the containment of the files a
    mission reads (``--trust-paths``)."""
    path = Path(path)
    limits = input_limits()
    raw = load_yaml_file(path, limits)
    policy = PathPolicy(mission_file=path, trusted=trust_paths)
    ctx = _Ctx(
        registry=registry,
        mission_dir=path.resolve().parent,
        limits=limits,
        paths=policy,
    )
    ctx.include_stack.append(path.resolve())
    try:
        return _load(path, raw, overrides or [], ctx, tuple(plugin_modules))
    except _TooBig as exc:
        raise MissionError([*ctx.problems, exc.problem]) from None
    except RecursionError:  # a bound above should come first: this is the backstop
        problem = Problem("the mission is nested too deeply to read", Loc(str(path)))
        raise MissionError([*ctx.problems, problem]) from None


def _load(
    path: Path, raw: Any, overrides: list[str], ctx: _Ctx, plugin_modules: tuple[str, ...]
) -> Mission:
    file_loc = Loc(str(path), 1, 1)
    if not isinstance(raw, PosDict):
        raise MissionError([Problem("a mission file must be a mapping of sections", file_loc)])

    known_sections = sections()
    allowed = list(CORE_KEYS) + list(known_sections)
    for key in raw:
        if key not in allowed:
            ctx.problem(
                f"unknown top-level key '{key}'",
                raw.key_loc(key),
                hint=did_you_mean(str(key), allowed),
            )
    if "tree" not in raw:
        ctx.problem("a mission needs a 'tree'", file_loc)

    header_raw = {k: raw[k] for k in raw if k in CORE_KEYS and k != "tree"}
    header = _validate_model(MissionHeader, header_raw, raw, ctx, "")
    if header is None:
        raise MissionError(ctx.problems)

    _check_plugins(header.plugins, raw, ctx, plugin_modules)

    params = dict(header.params)
    bb_values = dict(header.blackboard)
    doc = raw
    for text in overrides:
        _apply_override(text, doc, params, bb_values, ctx, known_sections)
    for loc, where, value in non_finite_numbers(doc, file_loc):
        ctx.problem(
            f"{where}: {value} is not a finite number (a mission holds no NaN or infinity)",
            loc,
            hint="write the number itself (a limit of NaN would pass every check)",
        )
    for name, value in ctx.overridden:  # --set values of parameters, nested too
        for _, where, bad in non_finite_numbers({name: value}, Loc("--set")):
            ctx.problem(f"{where}: {bad} is not a finite number", Loc("--set"))
    if ctx.problems:
        raise MissionError(ctx.problems)

    settings: dict[str, Any] = {}
    substituted: dict[str, Any] = {}  # sections as they run, for the run's record
    for name, section in known_sections.items():
        value = doc.get(name, PosDict())
        if not isinstance(value, dict):
            ctx.problem(f"section '{name}' must be a mapping", doc.value_loc(name))
            continue
        value = _substitute(value, params, ctx, doc.value_loc(name) if name in doc else file_loc)
        if name in doc:
            substituted[name] = value
        model = _validate_model(section.model, value, value, ctx, "", prefix=name)
        if model is not None:
            settings[name] = model
    checked_from = dict(settings)
    if len(settings) == len(known_sections):
        for check in checks():
            try:
                found = check(settings, ctx.paths)
            except MissionError as exc:  # a file the check reads is wrong (the site file)
                ctx.problems.extend(exc.problems)
                continue
            for key, message in found:
                section, _, rest = key.partition(".")
                container = substituted.get(section)
                where = (
                    locate(container, tuple(rest.split(".")) if rest else (), file_loc)
                    if container is not None
                    else file_loc
                )
                ctx.problem(f"{key}: {message}", where)

    raw_bb = doc.get("blackboard")
    for key in list(bb_values):  # blackboard defaults may use parameters too
        loc = raw_bb.value_loc(key) if isinstance(raw_bb, PosDict) and key in raw_bb else file_loc
        bb_values[key] = _substitute(bb_values[key], params, ctx, loc)
        if not isinstance(key, str) or not _KEY_NAME.fullmatch(key):
            ctx.problem(f"blackboard key {key!r} is not a key name", loc)
            continue
        ctx.writes.add(storage_key(ROOT_SCOPE.resolve(str(key))))

    root = None
    if "tree" in doc:
        tree_raw = _substitute(doc["tree"], params, ctx, doc.value_loc("tree"))
        substituted["tree"] = tree_raw
        root = _parse_node(tree_raw, doc.value_loc("tree"), "", ROOT_SCOPE, ctx)
    _check_reads(ctx)
    _check_services(ctx, settings.get("world"))
    if ctx.problems:
        raise MissionError(ctx.problems)
    assert root is not None

    resolved = plain(doc)
    resolved.update({k: plain(v) for k, v in substituted.items()})
    resolved["params"] = plain(params)
    resolved["blackboard"] = plain(bb_values)
    for name, model in settings.items():  # a check replaced it (the site's floors): record
        if model is not checked_from.get(name):  # the settings in force
            resolved[name] = model.model_dump(mode="json", exclude_unset=True)
    return Mission(
        name=header.mission,
        description=header.description,
        file=path,
        params=params,
        blackboard=bb_values,
        plugins=list(header.plugins),
        settings=settings,
        root=root,
        resolved=resolved,
        plugin_modules=tuple(plugin_modules),
        trust_paths=ctx.paths.trusted,
    )


def _check_plugins(
    names: list[str], raw: PosDict, ctx: _Ctx, plugin_modules: tuple[str, ...]
) -> None:
    """Import what the person running the mission allowed (``plugin_modules``); check,
    without importing anything, that each of the mission's ``plugins:`` is an installed
    plugin package or one of those modules."""
    for module in plugin_modules:
        try:
            ctx.registry.load_modules([module])
        except ImportError as exc:
            ctx.problem(
                f"--plugin {module}: cannot be imported ({exc})",
                Loc("--plugin"),
                hint="check the module name and that its folder is on PYTHONPATH",
            )
    installed = ctx.registry.installed_plugins()
    for i, name in enumerate(names):
        if name in installed or name in plugin_modules:
            continue
        known = sorted({*installed, *plugin_modules})
        ctx.problem(
            f"plugin '{name}' is not an installed pogs-bt plugin package: nothing was imported",
            raw["plugins"].item_loc(i),
            hint=(
                "install the package that registers it under the entry point group "
                "pogs_bt.behaviors, or allow a module with --plugin "
                + name
                + (f" (installed: {', '.join(known)})" if known else "")
            ),
        )
    ctx.registry.ensure_loaded()


def validate_files(
    paths: list[Path],
    plugin_modules: tuple[str, ...] | list[str] = (),
    trust_paths: bool = False,
) -> dict[Path, list[Problem]]:
    """Load each file; the problems of each (empty when valid)."""
    results: dict[Path, list[Problem]] = {}
    for path in paths:
        try:
            load(path, plugin_modules=plugin_modules, trust_paths=trust_paths)
            results[path] = []
        except MissionError as exc:
            results[path] = exc.problems
    return results


# --- overrides and parameters ----------------------------------------------------------


def _apply_override(
    text: str,
    doc: PosDict,
    params: dict[str, Any],
    bb_values: dict[str, Any],
    ctx: _Ctx,
    known_sections: dict[str, Any],
) -> None:
    where = Loc("--set")
    if "=" not in text:
        ctx.problem(f"--set {text!r}: expected KEY=VALUE", where)
        return
    key, _, value_text = text.partition("=")
    key = key.strip()
    value = parse_scalar(value_text)
    if key in params:
        params[key] = value
        ctx.overridden.append((key, value))
    elif key in bb_values:
        bb_values[key] = value
        ctx.overridden.append((key, value))
    elif "." in key and key.split(".", 1)[0] in known_sections:
        section, *parts = key.split(".")
        if not all(_SETTING_NAME.fullmatch(part) for part in parts):
            ctx.problem(f"--set {key}: each part of a setting's name is a key name", where)
            return
        if section not in doc:
            doc[section] = PosDict(loc=where)
            doc.key_locs[section] = doc.value_locs[section] = where
        target = doc[section]
        if not isinstance(target, PosDict):
            ctx.problem(f"--set {key}: section '{section}' is not a mapping", where)
            return
        for part in parts[:-1]:
            nxt = target.get(part)
            if nxt is None:
                nxt = PosDict(loc=where)
                target[part] = nxt
                target.key_locs[part] = target.value_locs[part] = where
            if not isinstance(nxt, PosDict):
                ctx.problem(f"--set {key}: '{part}' is not a mapping", where)
                return
            target = nxt
        target[parts[-1]] = value
        target.value_locs[parts[-1]] = where  # a problem with it is the --set's
        target.key_locs.setdefault(parts[-1], where)
    else:
        ctx.problem(
            f"--set {key}: no mission parameter or blackboard value of that name",
            where,
            hint=did_you_mean(key, [*params, *bb_values])
            or "declare it under params: or blackboard:",
        )


def _substitute(value: Any, params: dict[str, Any], ctx: _Ctx, loc: Loc) -> Any:
    """Replace ``${name}`` by parameter values, keeping positions; unknown names are problems."""
    if isinstance(value, PosDict):
        out = PosDict()
        out.loc, out.key_locs, out.value_locs = (
            value.loc,
            dict(value.key_locs),
            dict(value.value_locs),
        )
        for k, v in value.items():
            out[k] = _substitute(v, params, ctx, value.value_loc(k))
        return out
    if isinstance(value, PosList):
        out_list = PosList(
            _substitute(v, params, ctx, value.item_loc(i)) for i, v in enumerate(value)
        )
        out_list.loc, out_list.item_locs = value.loc, list(value.item_locs)
        return out_list
    if isinstance(value, str) and "${" in value:
        whole = _PARAM_WHOLE.match(value)
        if whole:
            name = whole.group(1)
            if name not in params:
                ctx.problem(f"unknown parameter ${{{name}}}", loc, hint=did_you_mean(name, params))
                return value
            return copy.deepcopy(params[name])

        def sub(m: re.Match[str]) -> str:
            name = m.group(1)
            if name not in params:
                ctx.problem(f"unknown parameter ${{{name}}}", loc, hint=did_you_mean(name, params))
                return m.group(0)
            return str(params[name])

        return _PARAM_PART.sub(sub, value)
    return value


# --- pydantic errors -> located problems -----------------------------------------------


def _validate_model(
    model: type[BaseModel],
    data: Any,
    container: Any,
    ctx: _Ctx,
    path: str,
    prefix: str = "",
) -> BaseModel | None:
    try:
        return model.model_validate(plain(data))
    except ValidationError as exc:
        ctx.problems.extend(locate_errors(exc, container, prefix, path, model))
        return None


# --- the tree --------------------------------------------------------------------------


def _split_node(raw: Any, loc: Loc, parent_path: str, ctx: _Ctx) -> tuple[str, PosDict] | None:
    if isinstance(raw, str):
        return raw, PosDict(loc=loc)
    if not isinstance(raw, PosDict) or len(raw) != 1:
        keys = list(raw) if isinstance(raw, dict) else []
        hint = "write each node as `- type: {params...}`"
        if len(keys) > 1:
            hint = (
                f"found several keys {keys}; a node is one key (its type) with a mapping under it"
            )
        ctx.problem(
            "expected a node: a mapping with one key, the node type", loc, parent_path, hint
        )
        return None
    (type_name,) = raw.keys()
    body = raw[type_name]
    if body is None:
        body = PosDict(loc=raw.value_loc(type_name))
    if not isinstance(body, PosDict):
        ctx.problem(
            f"the body of '{type_name}' must be a mapping of parameters",
            raw.value_loc(type_name),
            parent_path,
            hint=f"e.g. `{type_name}: {{name: my_node}}`",
        )
        return None
    body.loc = raw.key_loc(type_name)
    return str(type_name), body


def _default_names(raws: list[Any]) -> list[str | None]:
    """Unnamed siblings of one type are called type, type_2, type_3 ... so paths stay unique."""
    seen: dict[str, int] = {}
    names: list[str | None] = []
    for raw in raws:
        type_name = (
            raw
            if isinstance(raw, str)
            else next(iter(raw), None)
            if isinstance(raw, dict)
            else None
        )
        body = raw.get(type_name) if isinstance(raw, dict) and type_name is not None else None
        if type_name is None or (isinstance(body, dict) and "name" in body):
            names.append(None)
            continue
        seen[type_name] = seen.get(type_name, 0) + 1
        names.append(type_name if seen[type_name] == 1 else f"{type_name}_{seen[type_name]}")
    return names


def _parse_node(
    raw: Any, loc: Loc, parent_path: str, scope: Scope, ctx: _Ctx, default_name: str | None = None
) -> NodeDef | None:
    ctx.count_node(loc)
    depth = parent_path.count("/") + 2 if parent_path else 1
    if depth > ctx.limits.max_tree_depth:
        ctx.problem(
            f"the tree is more than {ctx.limits.max_tree_depth} levels deep here: refused",
            loc,
            parent_path,
            hint="POGS_BT_MAX_TREE_DEPTH raises the bound",
        )
        return None
    split = _split_node(raw, loc, parent_path, ctx)
    if split is None:
        return None
    type_name, body = split
    if len(type_name) > 200:
        ctx.problem("a node type name is at most 200 characters", body.loc, parent_path)
        return None
    real = ctx.registry.resolve_name(type_name)
    if real is None:
        ctx.problem(
            f"unknown node type '{type_name}'",
            body.loc,
            parent_path,
            hint=did_you_mean(type_name, ctx.registry.names()),
        )
        return None
    node_type = ctx.registry.get(real)
    name = body.get("name", default_name or type_name)
    if (
        not isinstance(name, str)
        or not name
        or "/" in name
        or len(name) > 200
        or _CONTROL_CHARS.search(name)
    ):
        shown = repr(name) if len(repr(name)) < 60 else repr(name)[:57] + "..."
        ctx.problem(
            f"node name must be printable text of at most 200 characters, without '/': {shown}",
            body.value_loc("name"),
        )
        name = type_name
    path = f"{parent_path}/{name}" if parent_path else name

    if real == "subtree":
        return _parse_subtree(body, name, path, scope, ctx)

    node = NodeDef(
        type=real, name=name, path=path, category=node_type.category, loc=body.loc, scope=scope
    )
    _parse_params(node, node_type, body, ctx)
    _parse_children(node, node_type, body, scope, ctx)
    return node


def _parse_children(
    node: NodeDef, node_type: NodeType, body: PosDict, scope: Scope, ctx: _Ctx
) -> None:
    structural = {"children"} if node_type.takes_children else set()
    if node_type.takes_child:
        structural = {"child", "condition"} if node_type.name == "guard" else {"child"}
    for key in ("children", "child", "condition"):
        if key in body and key not in structural:
            what = {"composite": "a composite", "decorator": "a decorator"}.get(
                node_type.category, f"an {node_type.category}"
            )
            hint = (
                "use 'children: [...]'"
                if node_type.takes_children
                else ("use 'child: {...}'" if node_type.takes_child else "leaves have no children")
            )
            ctx.problem(
                f"'{key}' is not allowed on {what} ('{node_type.name}')",
                body.key_loc(key),
                node.path,
                hint,
            )
    if node_type.takes_children:
        children_raw = body.get("children")
        if not isinstance(children_raw, PosList) or not children_raw:
            ctx.problem(
                f"'{node_type.name}' needs a non-empty 'children' list",
                body.value_loc("children") if "children" in body else body.loc,
                node.path,
            )
            return
        defaults = _default_names(list(children_raw))
        for i, child_raw in enumerate(children_raw):
            child = _parse_node(
                child_raw, children_raw.item_loc(i), node.path, scope, ctx, defaults[i]
            )
            if child is not None:
                node.children.append(child)
    elif node_type.takes_child:
        wanted = ["condition", "child"] if node_type.name == "guard" else ["child"]
        for key in wanted:
            if key not in body:
                ctx.problem(f"'{node_type.name}' needs a '{key}'", body.loc, node.path)
                continue
            child = _parse_node(body[key], body.value_loc(key), node.path, scope, ctx)
            if child is not None:
                node.children.append(child)
    _check_sibling_names(node, ctx)
    if node.type == "parallel" and node.values.get("policy") == "selected":
        names = {c.name for c in node.children}
        for chosen in node.values.get("selected", []):
            if chosen not in names:
                ctx.problem(
                    f"parallel 'selected' names '{chosen}', which is not a child",
                    body.value_loc("selected"),
                    node.path,
                    hint=did_you_mean(chosen, names),
                )


def _check_sibling_names(node: NodeDef, ctx: _Ctx) -> None:
    seen: dict[str, NodeDef] = {}
    for child in node.children:
        if child.name in seen:
            ctx.problem(
                f"two children of '{node.path}' are both named '{child.name}'",
                child.loc,
                child.path,
                hint=f"the first is at {seen[child.name].loc}; give each a distinct 'name:'",
            )
        else:
            seen[child.name] = child


def _parse_params(node: NodeDef, node_type: NodeType, body: PosDict, ctx: _Ctx) -> None:
    model = node_type.params
    fields = model.model_fields
    control = node_type.category in ("composite", "decorator")
    literals: dict[str, Any] = {}
    for key, value in body.items():
        if key in STRUCTURE_KEYS:
            continue
        loc = body.value_loc(key)
        if key not in fields:
            ctx.problem(
                f"unknown parameter '{key}' for '{node_type.name}'",
                body.key_loc(key),
                node.path,
                hint=did_you_mean(str(key), fields) or f"'{node_type.name}' takes no parameters",
            )
            continue
        node.display[key] = plain(value)
        marker = field_marker(model, key)
        if marker is OUTPUT or isinstance(marker, _KeyMarker):
            _parse_key_param(node, key, value, loc, marker, ctx)
            continue
        reads = (isinstance(value, list) and any(parse_ref(v) is not None for v in value)) or (
            parse_ref(value) is not None
        )
        if reads and control:
            ctx.problem(
                f"'{key}' of '{node_type.name}' cannot read the blackboard ({plain(value)})",
                loc,
                node.path,
                hint="control-node parameters are fixed when the tree is built; use ${param}",
            )
            continue
        if isinstance(value, list) and any(parse_ref(v) is not None for v in value):
            items: list[Any] = []
            for v in value:
                r = parse_ref(v)
                if r is None:
                    items.append(plain(v))
                    continue
                absolute = node.scope.resolve(r.key)
                items.append(Ref(r.key, absolute))
                ctx.reads.append((absolute, loc, node.path))
            node.values[key] = RefList(tuple(items))
            continue
        ref = parse_ref(value)
        if ref is not None:
            absolute = node.scope.resolve(ref.key)
            node.values[key] = Ref(ref.key, absolute)
            ctx.reads.append((absolute, loc, node.path))
            continue
        if isinstance(value, str) and not control and _accepts_text(model, key):
            template = parse_template(value)
            if template is not None:
                refs = tuple(Ref(r.key, node.scope.resolve(r.key)) for r in template.refs)
                node.values[key] = Template(template.text, refs)
                ctx.reads.extend((r.absolute, loc, node.path) for r in refs)
                continue
        if looks_like_ref(value) and not _accepts_text(model, key):
            ctx.problem(
                f"'{key}': {value!r} looks like a blackboard reference but is not one",
                loc,
                node.path,
                hint="a reference is {key_name} (letters, digits, _ - . /)",
            )
            continue
        path_kind = path_marker(model, key)
        if path_kind is not None and isinstance(value, str) and value:
            problem = (
                output_path_problem(value)
                if path_kind.kind == "output"
                else ctx.paths.read_problem(value)
            )
            if problem:
                ctx.problem(f"'{key}' of '{node_type.name}': {problem}", loc, node.path)
                continue
        try:
            node.values[key] = field_adapter(model, key).validate_python(plain(value))
            literals[key] = node.values[key]
        except ValidationError as exc:
            nested = _nested_model(fields[key].annotation)
            if nested is not None and isinstance(value, PosDict):
                # a mapping of settings: each error located at its own key
                ctx.problems.extend(locate_errors(exc, value, key, node.path, nested))
                continue
            err = exc.errors()[0]
            ctx.problem(
                f"parameter '{key}' of '{node_type.name}': {err['msg']} (got {plain(value)!r})",
                loc,
                node.path,
                hint=fields[key].description or "",
            )
    for fname, info in fields.items():
        if info.is_required() and fname not in body:
            ctx.problem(
                f"'{node_type.name}' needs parameter '{fname}'",
                body.loc,
                node.path,
                hint=info.description or "",
            )
    for fname, info in fields.items():
        marker = field_marker(model, fname)
        if fname not in node.keys and (marker is OUTPUT or isinstance(marker, _KeyMarker)):
            default = (
                info.get_default(call_default_factory=True) if not info.is_required() else None
            )
            if isinstance(default, str) and default:
                absolute = node.scope.resolve(default)
                node.keys[fname] = absolute
                if marker is OUTPUT or marker.access == "write":
                    ctx.writes.add(storage_key(absolute))
    for local in (*node_type.reads, *node_type.writes):
        node.fixed_keys[local] = node.scope.resolve(local)
    for local in node_type.writes:
        ctx.writes.add(storage_key(node.fixed_keys[local]))
    for local in node_type.reads:
        ctx.reads.append((node.fixed_keys[local], node.loc, node.path))
    ctx.belief_writes.update(node_type.belief.writes)
    for needed in node_type.belief.needs:
        ctx.belief_needs.append((needed, node_type.name, node.loc, node.path))
    for service in node_type.services:
        ctx.service_needs.append((service, node_type.name, node.loc, node.path))
    if control:
        try:
            filled = model.model_validate({**literals})
            node.values = {k: getattr(filled, k) for k in fields}
        except ValidationError:
            pass  # already reported field by field above
    elif set(body) <= set(literals):  # every value known now: the model's own rules too
        try:
            model.model_validate({**literals})
        except ValidationError as exc:
            for err in exc.errors():
                if not err["loc"]:  # field errors were reported field by field above
                    msg = err["msg"].removeprefix("Value error, ")
                    ctx.problem(f"'{node_type.name}': {msg}", body.loc, node.path)


def _nested_model(annotation: Any) -> type[BaseModel] | None:
    """The model a parameter holds (``Model`` or ``Model | None``), or None."""
    for kind in (annotation, *get_args(annotation)):
        if isinstance(kind, type) and issubclass(kind, BaseModel):
            return kind
    return None


def _accepts_text(model: type[BaseModel], key: str) -> bool:
    annotation = model.model_fields[key].annotation
    return annotation is str or annotation is Any or annotation == (str | None)


def _parse_key_param(node: NodeDef, key: str, value: Any, loc: Loc, marker: Any, ctx: _Ctx) -> None:
    ref = parse_ref(value)
    if ref is not None:
        local = ref.key
    elif isinstance(value, str) and re.fullmatch(r"/?[A-Za-z_][\w\-./]*", value):
        local = value
    else:
        ctx.problem(
            f"'{key}' names a blackboard key: write it as {{key}} or key (got {value!r})",
            loc,
            node.path,
        )
        return
    absolute = node.scope.resolve(local)
    node.keys[key] = absolute
    if marker is OUTPUT or marker.access == "write":
        ctx.writes.add(storage_key(absolute))


# --- subtrees --------------------------------------------------------------------------


def _subtree_candidates(file_text: str, ctx: _Ctx) -> list[Path]:
    """Where ``file_text`` may be, in search order: beside the including file, its
    ``trees/``, the mission's folder and its ``trees/``, the project's ``trees/``, the
    bundled trees. Not resolved: a link is judged by :func:`_include_problem`."""
    names = (
        [file_text] if file_text.endswith((".yaml", ".yml")) else [f"{file_text}.yaml", file_text]
    )
    here = ctx.include_stack[-1].parent
    bases = [
        here,
        here / "trees",
        ctx.mission_dir,
        ctx.mission_dir / "trees",
        ctx.mission_dir.parent / "trees",
        PACKAGE_TREES,
    ]
    out: list[Path] = []
    for base in bases:
        for name in names:
            candidate = base / name
            if candidate not in out:
                out.append(candidate)
    return out


def _include_roots(ctx: _Ctx) -> list[Path]:
    """The folders a subtree file may lie in, once links are resolved."""
    roots = [ctx.mission_dir, ctx.mission_dir.parent / "trees", PACKAGE_TREES]
    return [r.resolve() for r in roots]


def _name_problem(file_text: str) -> str:
    """Why ``file_text`` cannot name a subtree file ('' when it can)."""
    if "\x00" in file_text or len(file_text) > 255:
        return "not a usable file name"
    if PurePath(file_text).is_absolute() or file_text.startswith("~"):
        return "a subtree is named relative to the mission's folders, not by an absolute path"
    if ".." in PurePath(file_text).parts:
        return "a subtree file may not climb out of the mission's folders ('..')"
    return ""


def _include_problem(found: Path, ctx: _Ctx) -> str:
    """Why the found subtree file may not be read ('' when it may): a link that leads
    outside the mission's folder, the project's trees/ and the bundled trees."""
    if ctx.paths.trusted:
        return ""
    real = found.resolve()
    for root in _include_roots(ctx):
        try:
            real.relative_to(root)
            return ""
        except ValueError:
            continue
    return (
        f"{found} leads outside the mission's folders (to {real}); "
        "--trust-paths allows it for a trusted layout"
    )


def _parse_subtree(body: PosDict, name: str, path: str, scope: Scope, ctx: _Ctx) -> NodeDef | None:
    from pogs_bt.behaviors.control import SubtreeNode

    for key in body:
        if key not in ("name", "file", "args", "remap"):
            ctx.problem(
                f"unknown key '{key}' for 'subtree'",
                body.key_loc(key),
                path,
                hint=did_you_mean(str(key), ["name", "file", "args", "remap"]),
            )
    file_text = body.get("file")
    if not isinstance(file_text, str) or not file_text:
        ctx.problem("'subtree' needs 'file': the subtree file to include", body.loc, path)
        return None
    problem = _name_problem(file_text)
    if problem:
        ctx.problem(f"subtree file '{file_text[:80]}': {problem}", body.value_loc("file"), path)
        return None
    if len(ctx.include_stack) > ctx.limits.max_include_depth:
        ctx.problem(
            f"subtrees nested more than {ctx.limits.max_include_depth} deep: refused",
            body.value_loc("file"),
            path,
            hint="POGS_BT_MAX_INCLUDE_DEPTH raises the bound",
        )
        return None
    ctx.includes += 1
    if ctx.includes > ctx.limits.max_includes:
        raise _TooBig(
            Problem(
                f"more than {ctx.limits.max_includes} subtree includes: refused",
                body.value_loc("file"),
                path,
                hint="POGS_BT_MAX_INCLUDES raises the bound",
            )
        )
    if "name" not in body:
        name = Path(file_text).stem
        path = f"{path.rsplit('/', 1)[0]}/{name}" if "/" in path else name
    candidates = _subtree_candidates(file_text, ctx)
    found = next((c for c in candidates if c.is_file()), None)
    if found is not None:
        problem = _include_problem(found, ctx)
        if problem:
            ctx.problem(f"subtree file '{file_text}': {problem}", body.value_loc("file"), path)
            return None
        found = found.resolve()
    if found is None:
        searched = ", ".join(dict.fromkeys(str(c.parent) for c in candidates))
        ctx.problem(
            f"subtree file '{file_text}' not found",
            body.value_loc("file"),
            path,
            hint=f"searched {searched}",
        )
        return None
    if found in ctx.include_stack:
        chain = " -> ".join(p.name for p in [*ctx.include_stack, found])
        ctx.problem(
            f"include cycle: {chain}",
            body.value_loc("file"),
            path,
            hint="a subtree may not include itself, directly or through others",
        )
        return None

    try:
        raw = load_yaml_file(found, ctx.limits)
    except MissionError as exc:
        ctx.problems.extend(exc.problems)
        return None
    if not isinstance(raw, PosDict) or "tree" not in raw:
        ctx.problem(
            f"{found.name} is not a subtree file (needs 'subtree:' and 'tree:')",
            Loc(str(found), 1, 1),
            path,
        )
        return None
    header_data = {k: v for k, v in raw.items() if k != "tree"}
    header = _validate_model(SubtreeHeader, header_data, raw, ctx, path)
    if header is None:
        return None

    declared = {k: _param_decl(v) for k, v in header.params.items()}
    args = body.get("args") or PosDict()
    if not isinstance(args, dict):
        ctx.problem("'args' must be a mapping of parameter values", body.value_loc("args"), path)
        args = PosDict()
    values: dict[str, Any] = {}
    for key, value in args.items():
        if key not in declared:
            ctx.problem(
                f"subtree '{header.subtree}' has no parameter '{key}'",
                args.key_loc(key) if isinstance(args, PosDict) else body.loc,
                path,
                hint=did_you_mean(str(key), declared),
            )
            continue
        ref = parse_ref(value)
        # A reference passed as an argument reads the *caller's* key: pin it absolute.
        values[key] = f"{{{scope.resolve(ref.key)}}}" if ref is not None else plain(value)
    for key, (default, required) in declared.items():
        if key not in values:
            if required:
                ctx.problem(
                    f"subtree '{header.subtree}' needs argument '{key}'",
                    body.loc,
                    path,
                    hint=f"add it under args: in {body.loc}",
                )
            else:
                values[key] = copy.deepcopy(default)

    remaps: dict[str, str] = {}
    remap_raw = body.get("remap") or {}
    if not isinstance(remap_raw, dict):
        ctx.problem("'remap' must map subtree keys to parent keys", body.value_loc("remap"), path)
        remap_raw = {}
    for key, target in remap_raw.items():
        ref = parse_ref(target)
        target_key = ref.key if ref else target
        if not isinstance(target_key, str) or not re.fullmatch(r"/?[A-Za-z_][\w\-./]*", target_key):
            ctx.problem(
                f"remap '{key}': target must be a key name, got {target!r}",
                remap_raw.value_loc(key) if isinstance(remap_raw, PosDict) else body.loc,
                path,
            )
            continue
        remaps[str(key)] = scope.resolve(target_key)

    child_scope = scope.child(name, remaps)
    ctx.include_stack.append(found)
    try:
        tree_raw = _substitute(raw["tree"], values, ctx, raw.value_loc("tree"))
        root = _parse_node(tree_raw, raw.value_loc("tree"), path, child_scope, ctx)
    finally:
        ctx.include_stack.pop()
    node = NodeDef(
        type="subtree",
        name=name,
        path=path,
        category=SubtreeNode.category,
        loc=body.loc,
        scope=scope,
        display={
            "file": file_text,
            **({"args": values} if values else {}),
            **({"remap": plain(remap_raw)} if remap_raw else {}),
        },
        source=str(found),
    )
    if root is not None:
        node.children.append(root)
    return node


def _param_decl(value: Any) -> tuple[Any, bool]:
    """A subtree parameter is a plain default, or {default:, description:, required:}."""
    if isinstance(value, dict) and ({"default", "description", "required"} & set(value)):
        required = bool(value.get("required", "default" not in value))
        return value.get("default"), required
    return value, False


# --- what the world must offer -----------------------------------------------------------

SERVICE_HINTS = {
    "cameras": "configure world.cameras (docs/cameras.md), or run it in the simulator",
    "human": "the scripted person exists only in the simulator (world.backend: sim)",
    "truth": "only the simulator knows the truth (world.backend: sim)",
}


def _check_services(ctx: _Ctx, world: Any) -> None:
    """Each node's world services (robot, cameras ...) are among those the mission's
    world offers, where its backend declares them."""
    from pogs_bt import world as worlds

    if world is None or not ctx.service_needs:
        return
    found = worlds.backend(world.backend)
    if found is None or found.provides is None:
        return
    offered = found.provides(world.settings)
    for service, type_name, loc, path in ctx.service_needs:
        if service not in offered:
            has = ", ".join(sorted(offered)) or "nothing"
            ctx.problem(
                f"'{type_name}' needs the world's {service}; world.backend {world.backend} "
                f"offers {has} here",
                loc,
                path,
                hint=SERVICE_HINTS.get(service, ""),
            )


# --- blackboard reads ------------------------------------------------------------------


def _check_reads(ctx: _Ctx) -> None:
    for name, type_name, loc, path in ctx.belief_needs:
        if name not in ctx.belief_writes:
            writer = WRITTEN_BY.get(name)
            ctx.problem(
                f"'{type_name}' needs the robot's belief '{name}', which no node of this "
                "mission writes",
                loc,
                path,
                hint=f"a '{writer}' before it writes it" if writer else "",
            )
    known = set(ctx.writes)
    for absolute, loc, path in ctx.reads:
        head = storage_key(absolute)
        if head in known or is_well_known(head):
            continue
        ctx.problem(
            f"reads blackboard key {head}, which nothing writes",
            loc,
            path,
            hint=did_you_mean(head, known) or "set it under blackboard: or write it earlier",
        )

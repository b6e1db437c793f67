"""YAML loading that remembers where every key and value came from, within bounds.

PyYAML's safe loader drops positions and silently lets a duplicated key win;
missions need both: errors must point at ``file:line:col`` and a duplicated
key is almost always a mistake. Mappings load as :class:`PosDict` and lists as
:class:`PosList`; they behave like ``dict``/``list`` and carry marks.

A mission is untrusted data, so reading one is bounded (:class:`InputLimits`): only a
regular file, at most ``max_file_bytes``, strict UTF-8 without control characters,
nesting at most ``max_depth`` deep, at most ``max_aliases`` alias uses and
``max_expanded_nodes`` nodes once aliases are expanded (a billion-laughs document is
refused before anything is built from it), scalar mapping keys only. Every refusal is
a :class:`MissionError` naming the file, line and column.
"""

from __future__ import annotations

import math
import os
import re
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import yaml
from pydantic import ValidationError

from pogs_bt.errors import Loc, MissionError, Problem, did_you_mean
from pogs_bt.mission.limits import InputLimits, input_limits


class PosDict(dict):
    """A dict that knows the location of itself, of each key and of each value."""

    def __init__(self, *args: Any, loc: Loc | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.loc: Loc = loc or Loc("<generated>")
        self.key_locs: dict[Any, Loc] = {}
        self.value_locs: dict[Any, Loc] = {}

    def key_loc(self, key: Any) -> Loc:
        return self.key_locs.get(key, self.loc)

    def value_loc(self, key: Any) -> Loc:
        return self.value_locs.get(key, self.key_loc(key))


class PosList(list):
    """A list that knows the location of itself and of each item."""

    def __init__(self, *args: Any, loc: Loc | None = None) -> None:
        super().__init__(*args)
        self.loc: Loc = loc or Loc("<generated>")
        self.item_locs: list[Loc] = []

    def item_loc(self, index: int) -> Loc:
        if 0 <= index < len(self.item_locs):
            return self.item_locs[index]
        return self.loc


def _loc(file: str, node: yaml.Node) -> Loc:
    return Loc(file, node.start_mark.line + 1, node.start_mark.column + 1)


class _Refused(yaml.MarkedYAMLError):
    """A bound of :class:`InputLimits` or a rule of ours, at a position in the text."""

    def __init__(self, problem: str, mark: Any) -> None:
        super().__init__(problem=problem, problem_mark=mark)


_SCALAR_KEY = (str, int, float, bool, type(None))


def _kind_of(value: Any) -> str:
    """``value``'s kind in a user's words, for a refused mapping key."""
    if isinstance(value, list):
        return "a list"
    if isinstance(value, dict):
        return "a mapping"
    return f"a {type(value).__name__} value"


class _PosConstructor:
    """Constructors that keep positions and refuse duplicate and non-scalar keys."""

    file_name = "<string>"
    limits = InputLimits()

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> PosDict:
        self.flatten_mapping(node)  # type: ignore[attr-defined]
        result = PosDict()
        result.loc = _loc(self.file_name, node)
        result.key_locs = {}
        result.value_locs = {}
        for key_node, value_node in node.value:
            key = self.construct_object(key_node, deep=True)  # type: ignore[attr-defined]
            if not isinstance(key, _SCALAR_KEY):
                raise yaml.constructor.ConstructorError(
                    None,
                    None,
                    f"a mapping key must be a plain value (a name or a number), not "
                    f"{_kind_of(key)}",
                    key_node.start_mark,
                )
            if key in result:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
            result[key] = self.construct_object(value_node, deep=True)  # type: ignore[attr-defined]
            result.key_locs[key] = _loc(self.file_name, key_node)
            result.value_locs[key] = _loc(self.file_name, value_node)
        return result

    def construct_sequence(self, node: yaml.SequenceNode, deep: bool = False) -> PosList:
        result = PosList(
            self.construct_object(child, deep=True)  # type: ignore[attr-defined]
            for child in node.value
        )
        result.loc = _loc(self.file_name, node)
        result.item_locs = [_loc(self.file_name, child) for child in node.value]
        return result


def _too_deep(limits: InputLimits, mark: Any) -> _Refused:
    return _Refused(
        f"nested more than {limits.max_depth} levels deep: refused "
        "(POGS_BT_MAX_DEPTH raises the bound)",
        mark,
    )


def _too_many_aliases(limits: InputLimits, mark: Any) -> _Refused:
    return _Refused(
        f"more than {limits.max_aliases} alias uses (*name): refused "
        "(POGS_BT_MAX_ALIASES raises the bound)",
        mark,
    )


class _PosLoader(_PosConstructor, yaml.SafeLoader):
    """The pure-Python loader: the bounds are checked while composing."""

    def __init__(self, stream: str) -> None:
        super().__init__(stream)
        self._depth = 0
        self._aliases = 0

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            self._aliases += 1
            if self._aliases > self.limits.max_aliases:
                raise _too_many_aliases(self.limits, self.peek_event().start_mark)
            return super().compose_node(parent, index)
        self._depth += 1
        try:
            if self._depth > self.limits.max_depth:
                raise _too_deep(self.limits, self.peek_event().start_mark)
            return super().compose_node(parent, index)
        finally:
            self._depth -= 1


_FAST = bool(getattr(yaml, "__with_libyaml__", False))
_C_LOADER = getattr(yaml, "CSafeLoader", None)

if _FAST and _C_LOADER is not None:

    class _CPosLoader(_PosConstructor, _C_LOADER):  # type: ignore[misc, valid-type]
        """libyaml's parser and composer (many times faster): the bounds are checked on
        its events first (:func:`_check_events`), so it never composes past them."""

    _LOADERS: tuple[type, ...] = (_PosLoader, _CPosLoader)
else:
    _LOADERS = (_PosLoader,)
for _cls in _LOADERS:
    _cls.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _cls.construct_mapping)
    _cls.add_constructor(yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _cls.construct_sequence)


def _check_events(text: str, limits: InputLimits) -> None:
    """The nesting, alias and node bounds on libyaml's event stream (no recursion, nothing
    built): a document past them is refused before it is composed."""
    assert _C_LOADER is not None
    parser = _C_LOADER(text)
    depth = aliases = nodes = 0
    try:
        while parser.check_event():
            event = parser.get_event()
            if isinstance(event, yaml.MappingStartEvent | yaml.SequenceStartEvent):
                depth += 1
                nodes += 1
                if depth > limits.max_depth:
                    raise _too_deep(limits, event.start_mark)
            elif isinstance(event, yaml.MappingEndEvent | yaml.SequenceEndEvent):
                depth -= 1
            elif isinstance(event, yaml.AliasEvent):
                aliases += 1
                if aliases > limits.max_aliases:
                    raise _too_many_aliases(limits, event.start_mark)
            elif isinstance(event, yaml.ScalarEvent):
                nodes += 1
            if nodes > limits.max_expanded_nodes:
                raise _Refused(
                    f"more than {limits.max_expanded_nodes} nodes: refused "
                    "(POGS_BT_MAX_EXPANDED_NODES raises the bound)",
                    event.start_mark,
                )
    finally:
        parser.dispose()


def _expanded_size_check(root: yaml.Node, limit: int) -> None:
    """Refuse a node graph whose aliases expand past ``limit`` nodes, naming the
    innermost node that does, and one that holds itself (a recursive alias, which no
    mission needs and whose expansion never ends). Sizes are memoised: the graph is
    walked as the DAG it is, never expanded."""
    sizes: dict[int, int] = {}
    on_path: set[int] = set()
    stack: list[tuple[yaml.Node, bool]] = [(root, False)]
    while stack:
        node, children_done = stack.pop()
        if id(node) in sizes and not children_done:
            continue
        if isinstance(node, yaml.SequenceNode):
            children = list(node.value)
        elif isinstance(node, yaml.MappingNode):
            children = [n for pair in node.value for n in pair]
        else:
            sizes[id(node)] = 1
            continue
        if not children_done:
            on_path.add(id(node))
            stack.append((node, True))
            for child in children:
                if id(child) in on_path:
                    raise _Refused(
                        "a recursive alias (a node that holds itself): refused", child.start_mark
                    )
                if id(child) not in sizes:
                    stack.append((child, False))
            continue
        on_path.discard(id(node))
        size = 1 + sum(sizes[id(c)] for c in children)
        if size > limit:
            raise _Refused(
                f"expands to more than {limit} nodes once its aliases are expanded: refused "
                "(POGS_BT_MAX_EXPANDED_NODES raises the bound)",
                node.start_mark,
            )
        sizes[id(node)] = size


# C0 controls but tab, newline and carriage return; DEL; the C1 controls but NEL
_CONTROL = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f\x80-\x84\x86-\x9f]")


def _line_col(text: str, index: int) -> tuple[int, int]:
    line = text.count("\n", 0, index) + 1
    col = index - (text.rfind("\n", 0, index) + 1) + 1
    return line, col


def load_yaml_text(text: str, file_name: str, limits: InputLimits | None = None) -> Any:
    """Parse YAML text within ``limits``; every error is a located :class:`MissionError`."""
    bad = _CONTROL.search(text)
    if bad:
        line, col = _line_col(text, bad.start())
        code = ord(bad.group())
        raise MissionError(
            [
                Problem(
                    f"control character U+{code:04X} in the text: a mission is plain UTF-8 text",
                    Loc(file_name, line, col),
                )
            ]
        )
    limits = limits or input_limits()
    loader: Any = None
    try:
        if len(_LOADERS) > 1:
            _check_events(text, limits)
        loader = _LOADERS[-1](text)
        loader.file_name = file_name
        loader.limits = limits
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded_size_check(node, limits.max_expanded_nodes)
        return loader.construct_document(node)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        loc = Loc(file_name, mark.line + 1, mark.column + 1) if mark else Loc(file_name)
        what = exc.problem or str(exc)
        prefix = "" if isinstance(exc, _Refused) else "YAML syntax error: "
        if isinstance(exc, yaml.constructor.ConstructorError) and "duplicate" not in what:
            prefix = "YAML error: "
        raise MissionError([Problem(f"{prefix}{what}", loc)]) from None
    except yaml.YAMLError as exc:
        raise MissionError([Problem(f"YAML error: {exc}", Loc(file_name))]) from None
    finally:
        if loader is not None:
            loader.dispose()


def read_text_file(path: Path, limits: InputLimits | None = None, what: str = "file") -> str:
    """The text of a regular file of at most ``max_file_bytes``, strictly UTF-8.

    A FIFO, a device, a directory, an oversized file or bytes that are not UTF-8 are
    a :class:`MissionError` naming the file (and, for bad bytes, the line and
    column), raised before more than the cap is read."""
    limits = limits or input_limits()
    where = Loc(str(path))
    try:
        st = os.stat(path)
        if stat.S_ISDIR(st.st_mode):
            raise MissionError([Problem(f"{path} is a directory, not a {what}", where)])
        if not stat.S_ISREG(st.st_mode):
            raise MissionError(
                [Problem(f"{path} is not a regular file (a pipe, device or socket)", where)]
            )
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise MissionError([Problem(f"cannot read {path}: {exc.strerror}", where)]) from None
    with os.fdopen(fd, "rb") as fh:
        if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):  # replaced since the stat
            raise MissionError([Problem(f"{path} is not a regular file", where)])
        data = fh.read(limits.max_file_bytes + 1)
    if len(data) > limits.max_file_bytes:
        raise MissionError(
            [
                Problem(
                    f"{path} is larger than {limits.max_file_bytes} bytes: refused "
                    "(POGS_BT_MAX_FILE_BYTES raises the bound)",
                    where,
                )
            ]
        )
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise MissionError(
            [
                Problem(
                    f"{path} is UTF-16 (it starts with a byte-order mark); save it as UTF-8", where
                )
            ]
        )
    data = data.removeprefix(b"\xef\xbb\xbf")  # a UTF-8 byte-order mark is harmless
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        head = data[: exc.start].decode("utf-8", errors="replace")
        line, col = _line_col(head, len(head))
        raise MissionError(
            [
                Problem(
                    f"byte 0x{data[exc.start]:02x} is not UTF-8: save the file as UTF-8 text",
                    Loc(str(path), line, col),
                )
            ]
        ) from None


def load_yaml_file(path: Path, limits: InputLimits | None = None) -> Any:
    """Read and parse a YAML file within ``limits``; every problem is a clean error."""
    limits = limits or input_limits()
    return load_yaml_text(read_text_file(path, limits, "YAML file"), str(path), limits)


def parse_scalar(text: str) -> Any:
    """Interpret a command-line value the way YAML would (numbers, bools, lists, strings)."""
    try:
        value = load_yaml_text(text, "--set", InputLimits(max_depth=8, max_aliases=0))
    except MissionError:
        return text
    return text if value is None and text.strip() not in ("null", "~") else plain(value)


def plain(value: Any) -> Any:
    """Plain dicts and lists, without positions (for validation and records)."""
    if isinstance(value, dict):
        return {k: plain(v) for k, v in value.items()}
    if isinstance(value, list):
        return [plain(v) for v in value]
    return value


def non_finite_numbers(doc: Any, fallback: Loc) -> Iterator[tuple[Loc, str, float]]:
    """Where a document holds NaN or an infinity, as ``(location, dotted key, value)``
    (missions never need either, and a NaN limit would pass every comparison)."""
    stack: list[tuple[Any, Loc, str]] = [(doc, fallback, "")]
    while stack:
        value, loc, where = stack.pop()
        if isinstance(value, float) and not math.isfinite(value):
            yield loc, where or "value", value
        elif isinstance(value, dict):
            for k, v in value.items():
                here = value.value_loc(k) if isinstance(value, PosDict) else loc
                stack.append((v, here, f"{where}.{k}" if where else str(k)))
        elif isinstance(value, list):
            for i, v in enumerate(value):
                here = value.item_loc(i) if isinstance(value, PosList) else loc
                stack.append((v, here, f"{where}[{i}]"))


# --- pydantic errors -> located problems -----------------------------------------------


def locate(container: Any, err_loc: tuple[Any, ...], fallback: Loc) -> Loc:
    """The position of the value at ``err_loc`` inside a PosDict/PosList document."""
    loc = getattr(container, "loc", fallback)
    node = container
    for part in err_loc:
        if isinstance(node, PosDict) and part in node:
            loc = node.value_loc(part)
            node = node[part]
        elif isinstance(node, PosList) and isinstance(part, int) and part < len(node):
            loc = node.item_loc(part)
            node = node[part]
        else:
            break
    return loc


def _dig(container: Any, parts: tuple[Any, ...]) -> Any:
    node = container
    for part in parts:
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            return None
    return node


def _fields_at(model: Any, parts: tuple[Any, ...]) -> list[str]:
    """The field names of the (nested) model that ``parts`` leads to, for hints."""
    for part in parts:
        fields = getattr(model, "model_fields", None)
        if not fields or part not in fields:
            return []
        model = fields[part].annotation
    return list(getattr(model, "model_fields", None) or [])


def locate_errors(
    exc: ValidationError,
    container: Any,
    prefix: str = "",
    path: str = "",
    model: Any = None,
) -> list[Problem]:
    """One located :class:`Problem` per pydantic error, keys written ``prefix.a.b``;
    ``model`` (the validated class) gives 'did you mean' hints for unknown keys."""
    problems = []
    for err in exc.errors():
        where = ".".join(str(p) for p in (prefix, *err["loc"]) if p != "")
        loc = locate(container, tuple(err["loc"]), getattr(container, "loc", Loc("?")))
        if err["type"] == "extra_forbidden":
            bad = str(err["loc"][-1])
            parent = _dig(container, err["loc"][:-1])
            if isinstance(parent, PosDict):
                loc = parent.key_loc(bad)
            options = _fields_at(model, tuple(err["loc"][:-1]))
            problems.append(
                Problem(f"unknown key '{where}'", loc, path, hint=did_you_mean(bad, options))
            )
        elif err["type"] == "missing":
            problems.append(Problem(f"missing required key '{where}'", loc, path))
        else:
            msg = err["msg"].removeprefix("Value error, ")
            value = err.get("input")
            shown = repr(value)
            if len(shown) > 80:
                shown = shown[:77] + "..."
            problems.append(Problem(f"{where}: {msg} (got {shown})", loc, path))
    return problems

"""YAML loading that remembers where every key and value came from.

PyYAML's safe loader drops positions and silently lets a duplicated key win;
missions need both: errors must point at ``file:line:col`` and a duplicated
key is almost always a mistake. Mappings load as :class:`PosDict` and lists as
:class:`PosList`; they behave like ``dict``/``list`` and carry marks.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml

from pogs_bt.errors import Loc, MissionError, Problem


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


class _PosLoader(yaml.SafeLoader):
    file_name = "<string>"

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False) -> PosDict:
        self.flatten_mapping(node)
        result = PosDict()
        result.loc = _loc(self.file_name, node)
        result.key_locs = {}
        result.value_locs = {}
        for key_node, value_node in node.value:
            key = self.construct_object(key_node, deep=True)
            if key in result:
                raise yaml.constructor.ConstructorError(
                    None, None, f"duplicate key {key!r}", key_node.start_mark
                )
            result[key] = self.construct_object(value_node, deep=True)
            result.key_locs[key] = _loc(self.file_name, key_node)
            result.value_locs[key] = _loc(self.file_name, value_node)
        return result

    def construct_sequence(self, node: yaml.SequenceNode, deep: bool = False) -> PosList:
        result = PosList(self.construct_object(child, deep=True) for child in node.value)
        result.loc = _loc(self.file_name, node)
        result.item_locs = [_loc(self.file_name, child) for child in node.value]
        return result


_PosLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _PosLoader.construct_mapping
)
_PosLoader.add_constructor(
    yaml.resolver.BaseResolver.DEFAULT_SEQUENCE_TAG, _PosLoader.construct_sequence
)


def load_yaml_text(text: str, file_name: str) -> Any:
    """Parse YAML text; syntax errors become a :class:`MissionError` with a location."""
    loader = _PosLoader(text)
    loader.file_name = file_name
    try:
        return loader.get_single_data()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark or exc.context_mark
        loc = Loc(file_name, mark.line + 1, mark.column + 1) if mark else Loc(file_name)
        what = exc.problem or str(exc)
        raise MissionError([Problem(f"YAML syntax error: {what}", loc)]) from None
    except yaml.YAMLError as exc:
        raise MissionError([Problem(f"YAML error: {exc}", Loc(file_name))]) from None
    finally:
        loader.dispose()


def load_yaml_file(path: Path) -> Any:
    """Read and parse a YAML file; a missing or unreadable file is a clean error."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MissionError(
            [Problem(f"cannot read {path}: {exc.strerror}", Loc(str(path)))]
        ) from None
    return load_yaml_text(text, str(path))


def parse_scalar(text: str) -> Any:
    """Interpret a command-line value the way YAML would (numbers, bools, lists, strings)."""
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError:
        return text
    return text if value is None and text.strip() not in ("null", "~") else value

"""Parameter values that point at the blackboard: ``{key}`` and ``"picked {target}"``.

``{key}`` as the whole value reads that key at tick time, keeping its type.
Inside a longer string each ``{key}`` is replaced by the value's text; ``{{`` and
``}}`` give literal braces. ``${name}`` is different: a mission/subtree parameter
substituted once, at load time (see :mod:`pogs_bt.mission.loader`).
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Any

KEY_PATTERN = r"/?[A-Za-z_][\w\-]*(?:[./][A-Za-z_][\w\-]*)*"
_WHOLE = re.compile(r"^\{\s*(" + KEY_PATTERN + r")\s*\}$")
_PART = re.compile(r"(?<!\{)\{(" + KEY_PATTERN + r")\}(?!\})")
REF_JSON_PATTERN = r"^\{\s*" + KEY_PATTERN + r"\s*\}$"


@dataclass(frozen=True)
class Ref:
    """A whole-value blackboard reference; ``key`` as written, ``absolute`` once scoped."""

    key: str
    absolute: str = ""


@dataclass(frozen=True)
class Template:
    """A string with embedded references, rendered at tick time."""

    text: str
    refs: tuple[Ref, ...]


@dataclass(frozen=True)
class RefList:
    """A list whose elements may be whole-value references (``[a, "{target.name}"]``),
    each read at tick time; literal elements are kept as written."""

    items: tuple[Any, ...]

    @property
    def refs(self) -> tuple[Ref, ...]:
        return tuple(i for i in self.items if isinstance(i, Ref))


def parse_ref(value: Any) -> Ref | None:
    if isinstance(value, str):
        m = _WHOLE.match(value)
        if m:
            return Ref(m.group(1))
    return None


def parse_template(value: str) -> Template | None:
    refs = tuple(Ref(m.group(1)) for m in _PART.finditer(value))
    return Template(value, refs) if refs else None


def looks_like_ref(value: Any) -> bool:
    """True for strings that are meant as references but are malformed, e.g. ``{bad key}``."""
    return isinstance(value, str) and value.startswith("{") and value.endswith("}")


def render_template(template: Template, values: dict[str, Any]) -> str:
    """Replace each ``{key}`` by ``str(values[key])``; unescape doubled braces."""

    def sub(m: re.Match[str]) -> str:
        return str(values[m.group(1)])

    return _PART.sub(sub, template.text).replace("{{", "{").replace("}}", "}")

"""JSON Schema of the mission format, generated from the same models that validate it.

Editors with a YAML language server complete and check missions with it:
``# yaml-language-server: $schema=mission.schema.json`` at the top of a file.
"""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel

from pogs_bt.behaviors.base import OUTPUT, _KeyMarker, field_marker
from pogs_bt.mission.loader import MissionHeader
from pogs_bt.mission.sections import sections
from pogs_bt.plugins import REGISTRY, Registry
from pogs_bt.refs import KEY_PATTERN, REF_JSON_PATTERN

PARAM_JSON_PATTERN = r"^.*\$\{\s*[A-Za-z_]\w*\s*\}.*$"


def _inline(model: type[BaseModel]) -> dict[str, Any]:
    """A model's schema with its $defs hoisted into the caller's $defs."""
    return model.model_json_schema(ref_template="#/$defs/{model}")


def _node_schema(node_type: Any, defs: dict[str, Any]) -> dict[str, Any]:
    schema = _inline(node_type.params)
    defs.update(schema.pop("$defs", {}))
    props: dict[str, Any] = {}
    for fname, prop in schema.get("properties", {}).items():
        marker = field_marker(node_type.params, fname)
        if marker is OUTPUT or isinstance(marker, _KeyMarker):
            props[fname] = {
                "type": "string",
                "pattern": rf"^(\{{\s*{KEY_PATTERN}\s*\}}|{KEY_PATTERN})$",
                "description": prop.get("description", "") + " (a blackboard key)",
            }
            continue
        alternatives = [prop, {"$ref": "#/$defs/param_ref"}]
        if node_type.category in ("action", "condition"):
            alternatives.append({"$ref": "#/$defs/blackboard_ref"})
        props[fname] = {"anyOf": alternatives, "description": prop.get("description", "")}
    props["name"] = {"type": "string", "description": "Node name (unique among siblings)."}
    if node_type.takes_children:
        props["children"] = {"type": "array", "minItems": 1, "items": {"$ref": "#/$defs/node"}}
    if node_type.takes_child:
        props["child"] = {"$ref": "#/$defs/node"}
        if node_type.name == "guard":
            props["condition"] = {"$ref": "#/$defs/node"}
    required = [f for f in schema.get("required", [])]
    if node_type.takes_children:
        required.append("children")
    if node_type.takes_child:
        required.append("child")
    body: dict[str, Any] = {
        "type": "object",
        "properties": props,
        "additionalProperties": False,
        "description": node_type.summary,
    }
    if required:
        body["required"] = required
    return body


def mission_schema(registry: Registry = REGISTRY) -> dict[str, Any]:
    registry.ensure_loaded()
    defs: dict[str, Any] = {
        "blackboard_ref": {
            "type": "string",
            "pattern": REF_JSON_PATTERN,
            "description": "{key}: read from the blackboard at tick time.",
        },
        "param_ref": {
            "type": "string",
            "pattern": PARAM_JSON_PATTERN,
            "description": "${name}: a mission or subtree parameter, substituted at load time.",
        },
    }
    alternatives = []
    for name in registry.names(with_aliases=True):
        node_type = registry.get(name)
        def_name = f"node_{name}"
        if node_type.name == "subtree":
            body = _node_schema(node_type, defs)
            body["properties"].pop("child", None)
            body["required"] = ["file"]
        else:
            body = _node_schema(node_type, defs)
        bodies: list[dict[str, Any]] = [body]
        if not body.get("required"):
            bodies.append({"type": "null"})
        defs[def_name] = {
            "type": "object",
            "properties": {name: {"anyOf": bodies} if len(bodies) > 1 else body},
            "required": [name],
            "additionalProperties": False,
        }
        alternatives.append({"$ref": f"#/$defs/{def_name}"})
        if not body.get("required"):
            alternatives.append({"const": name})
    defs["node"] = {"anyOf": alternatives}

    header = _inline(MissionHeader)
    defs.update(header.pop("$defs", {}))
    properties = dict(header["properties"])
    properties["tree"] = {"$ref": "#/$defs/node"}
    for name, section in sections().items():
        section_schema = _inline(section.model)
        defs.update(section_schema.pop("$defs", {}))
        section_schema["description"] = section.description
        properties[name] = section_schema
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "title": "pogs-bt mission",
        "type": "object",
        "properties": properties,
        "required": ["mission", "tree"],
        "additionalProperties": False,
        "$defs": defs,
    }

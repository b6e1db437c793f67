"""Naming the objects of a scene model found without labels.

Label-free masks (``tabletop``) give objects without labels (``object``,
``object_2`` ...), which a language query in ``labels`` mode cannot find. A person names
them by number or by name: ``pogs-bt label MODEL_DIR --set 1="clothes iron"`` (written
into the model's ``meta.json``), or a mission's ``load_model: {labels: {...}}`` (in
memory, for that run). A label is what queries match; the object's name, which the
tracker and the records use, stays as it was.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from pogs_bt.errors import PogsError

META = "meta.json"


class LabelError(PogsError):
    """A label for an object the model does not have, or a model that cannot be labelled."""


def _key_of(objects: list[Any], key: str | int, get: Any) -> Any:
    """The object ``key`` names: its id (a number) or its name."""
    text = str(key).strip()
    for o in objects:
        if get(o, "name") == text or (text.isdigit() and int(text) == get(o, "id")):
            return o
    known = ", ".join(f"{get(o, 'id')} ({get(o, 'name')})" for o in objects)
    raise LabelError(f"no object '{text}'; objects: {known}")


def _set_labels(objects: list[Any], labels: Mapping[str | int, str], get: Any, put: Any) -> list:
    """Set each label in ``labels`` (id or name -> label) on its object, read with
    ``get(obj, field)`` and written with ``put(obj, label)``; (name, label) for each."""
    done = []
    for key, label in labels.items():
        label = str(label).strip()
        if not label:
            raise LabelError(f"an empty label for object '{key}'")
        obj = _key_of(objects, key, get)
        put(obj, label)
        done.append((get(obj, "name"), label))
    return done


def apply_labels(objects: list[Any], labels: Mapping[str | int, str]) -> list[tuple[str, str]]:
    """Set the labels of the objects named in ``labels`` (id or name -> label) on scene
    objects; returns (name, label) for each one set."""
    return _set_labels(objects, labels, getattr, lambda o, label: setattr(o, "label", label))


def model_objects(directory: Path) -> list[dict[str, Any]]:
    """The objects of the scene model saved in ``directory`` (id, name, label,
    gaussians, size in m), from its metadata alone."""
    meta = _read(directory)
    return list(meta["scene_model"]["objects"])


def label_model(directory: Path, labels: Mapping[str | int, str]) -> list[tuple[str, str]]:
    """Write ``labels`` (id or name -> label) into the saved model's metadata."""
    meta = _read(directory)
    objects = meta["scene_model"]["objects"]
    done = _set_labels(objects, labels, lambda o, k: o[k], lambda o, label: o.update(label=label))
    path = Path(directory) / META
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(meta, indent=1), encoding="utf-8")
    tmp.replace(path)
    return done


def _read(directory: Path) -> dict[str, Any]:
    path = Path(directory) / META
    if not path.is_file():
        raise LabelError(f"{directory} is not a saved scene model (no {META})")
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LabelError(f"{path}: not readable ({exc})") from None
    if "scene_model" not in meta:
        raise LabelError(f"{directory} holds a splat without objects: nothing to label")
    return meta


def unlabelled_hint(objects: list[Any]) -> str:
    """What to say when a query meets objects without labels."""
    names = ", ".join(f"{o.id} ({o.name})" for o in objects if not o.label)
    first = next((o for o in objects if not o.label), None)
    example = f'{first.id}="clothes iron"' if first is not None else '1="clothes iron"'
    return (
        f"objects without labels: {names}; name them with `pogs-bt label MODEL_DIR --set "
        f"{example}`, a load_model labels: mapping, or query with mode: clip"
    )

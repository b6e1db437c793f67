"""The tracker's settings as a mission writes them: ``track: {settings: {...}}``.

:class:`TrackerSettings` is made from :class:`~pogs_bt.perception.tracking.config.TrackerConfig`
itself (names, types, defaults, descriptions, ranges), so a new tracker setting is
reachable from missions, validated with file:line:col errors and listed by
``pogs-bt plugins`` without being declared twice.
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, create_model

from pogs_bt.perception.tracking.config import TrackerConfig


def _settings_model() -> type[BaseModel]:
    hints = typing.get_type_hints(TrackerConfig)
    fields: dict[str, Any] = {}
    for f in dataclasses.fields(TrackerConfig):
        kind = hints[f.name]
        bounds: dict[str, float] = {}
        if kind in (int, float):
            bounds["ge"] = f.metadata["ge"]
            if f.metadata["le"] is not None:
                bounds["le"] = f.metadata["le"]
        fields[f.name] = (kind, Field(f.default, description=f.metadata["doc"], **bounds))
    config = ConfigDict(extra="forbid", allow_inf_nan=False, strict=False)
    return create_model("TrackerSettings", __config__=config, **fields)


TrackerSettings = _settings_model()
TrackerSettings.__doc__ = "Any tracker setting (TrackerConfig): the rest keep their defaults."


def tracker_config(settings: BaseModel | None, **given: Any) -> TrackerConfig:
    """The tracker's configuration: the defaults, then ``settings`` (a
    :data:`TrackerSettings`), then the ``given`` values that are not None."""
    values = settings.model_dump() if settings is not None else {}
    values.update({k: v for k, v in given.items() if v is not None})
    return TrackerConfig(**values)


__all__ = ["TrackerSettings", "tracker_config"]

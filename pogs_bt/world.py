"""Worlds: what a mission runs against (simulator, real hardware, or nothing).

The ``world`` section picks a backend by name; each backend registers a settings
model and a factory. The factory builds the world object whose attributes are the
services behaviours ask for (``runtime.service("robot")``) and the clock of the run.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator
from pydantic_core import InitErrorDetails, PydanticCustomError

from pogs_bt.clock import Clock, SimClock, WallClock
from pogs_bt.errors import did_you_mean
from pogs_bt.mission.sections import register_section


@dataclass(frozen=True)
class WorldBackend:
    name: str
    settings: type[BaseModel]
    factory: Callable[[Any, Any, Clock], Any]  # (settings, mission, clock) -> world
    description: str
    simulated: bool = True
    clocks: tuple[str, ...] = ("auto", "sim", "wall")  # the world.clock values it runs on
    # the services (robot, gripper, cameras ...) a world with these settings offers, for
    # the loader's check of what the tree's nodes need; None: not declared, not checked
    provides: Callable[[Any], frozenset[str]] | None = None


_BACKENDS: dict[str, WorldBackend] = {}
_BACKEND_LOADERS: dict[str, str] = {}


def register_backend(backend: WorldBackend) -> None:
    _BACKENDS[backend.name] = backend


def register_backend_module(name: str, module: str) -> None:
    """Name a backend whose module is imported only when a mission asks for it."""
    _BACKEND_LOADERS[name] = module


def backend(name: str) -> WorldBackend | None:
    if name not in _BACKENDS and name in _BACKEND_LOADERS:
        import importlib

        importlib.import_module(_BACKEND_LOADERS[name])
    return _BACKENDS.get(name)


def backend_names() -> list[str]:
    return sorted(set(_BACKENDS) | set(_BACKEND_LOADERS))


class WorldSettings(BaseModel):
    """Which world the mission runs in; the other keys belong to that backend."""

    model_config = ConfigDict(extra="allow", allow_inf_nan=False)

    backend: str = Field("sim", description="World backend: sim, real, replay or empty.")
    clock: Literal["auto", "sim", "wall"] = Field(
        "auto", description="auto: simulated time for simulated worlds, wall time otherwise."
    )
    seed: int = Field(0, ge=0, lt=2**32, description="Random seed of everything simulated.")
    record: bool = Field(
        False,
        description="Record what the cameras saw and the joints into the run directory "
        "(recording/), for the replay world.",
    )

    @model_validator(mode="after")
    def _check_backend(self) -> WorldSettings:
        found = backend(self.backend)
        if found is None:
            raise ValueError(
                f"unknown world backend '{self.backend}'; "
                + did_you_mean(self.backend, backend_names())
            )
        if self.clock not in found.clocks:  # located at the clock, which may be a --set
            raise ValidationError.from_exception_data(
                "WorldSettings",
                [
                    InitErrorDetails(
                        type=PydanticCustomError(
                            "clock",
                            "does not suit world.backend {backend}: use {use}",
                            {"backend": self.backend, "use": " or ".join(found.clocks)},
                        ),
                        loc=("clock",),
                        input=self.clock,
                    )
                ],
            )
        extra = dict(self.model_extra or {})
        self.__dict__["backend_settings"] = found.settings.model_validate(extra)
        return self

    @property
    def settings(self) -> BaseModel:
        return self.__dict__["backend_settings"]

    def make_clock(self) -> Clock:
        simulated = backend(self.backend).simulated  # type: ignore[union-attr]
        use_sim = self.clock == "sim" or (self.clock == "auto" and simulated)
        return SimClock() if use_sim else WallClock()


register_section("world", WorldSettings, "The world backend (sim, real, empty) and its settings.")


class EmptySettings(BaseModel):
    model_config = ConfigDict(extra="forbid")


class EmptyWorld:
    """No robot, cameras or objects: for missions of generic behaviours only."""

    def __init__(self, clock: Clock) -> None:
        self.clock = clock

    def close(self) -> None:
        """Nothing to release."""


register_backend_module("sim", "pogs_bt.sim.world")
register_backend_module("real", "pogs_bt.real_world")
register_backend_module("replay", "pogs_bt.devices.replay")

register_backend(
    WorldBackend(
        name="empty",
        settings=EmptySettings,
        factory=lambda settings, mission, clock: EmptyWorld(clock),
        description="Nothing but a clock.",
        provides=lambda settings: frozenset(),
    )
)

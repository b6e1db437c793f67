"""Registry of a mission's top-level settings sections.

Each section (``world``, ``robot``, ``cameras``, ``perception``, ``executive`` ...)
belongs to the subsystem that reads it. The subsystem registers a pydantic model
under the section's name; the loader validates the section with it and the JSON
Schema includes it, so a new subsystem adds settings without touching the loader.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from pydantic import BaseModel, ConfigDict, Field

from pogs_bt.paths import PathPolicy


@dataclass(frozen=True)
class Section:
    name: str
    model: type[BaseModel]
    description: str
    owner: str


_SECTIONS: dict[str, Section] = {}

MissionCheck = Callable[[dict[str, BaseModel], PathPolicy], list[tuple[str, str]]]
"""A check across sections: given the validated sections by name (it may replace one,
e.g. with limits tightened) and where the mission may read, the problems as
``(dotted key, message)`` pairs; it may raise a MissionError for a file it reads."""
_CHECKS: list[MissionCheck] = []


def register_section(name: str, model: type[BaseModel], description: str) -> type[BaseModel]:
    _SECTIONS[name] = Section(name, model, description, model.__module__)
    return model


def register_check(check: MissionCheck) -> MissionCheck:
    """Run ``check`` on every mission once its sections are valid (e.g. the site's
    safety floors, which need both the world and the robot)."""
    if check not in _CHECKS:
        _CHECKS.append(check)
    return check


def sections() -> dict[str, Section]:
    _ensure_builtin_sections()
    return dict(_SECTIONS)


def checks() -> list[MissionCheck]:
    _ensure_builtin_sections()
    return list(_CHECKS)


def _ensure_builtin_sections() -> None:
    # Importing a subsystem's config module registers its section(s).
    import pogs_bt.motion.config
    import pogs_bt.world  # noqa: F401


class ExecutiveSettings(BaseModel):
    """How the executive ticks the tree."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    rate_hz: float = Field(
        20.0, ge=0.1, le=1000, description="Tick rate, Hz (mission clock; 0.1 to 1000)."
    )
    max_duration_s: float | None = Field(
        None,
        gt=0,
        le=1e7,
        description="Fail the run after this many seconds of mission time (simulated or "
        "wall, whichever clock the run uses).",
    )
    max_wall_s: float | None = Field(
        None,
        gt=0,
        le=1e7,
        description="Fail the run after this many wall-clock seconds, whatever the mission "
        "clock (a simulated run holds its clock still while it computes).",
    )
    max_ticks: int | None = Field(
        None, ge=1, le=10**9, description="Fail the run after this many ticks."
    )
    snapshot_s: float = Field(
        5.0,
        ge=0.1,
        le=3600,
        description="How often metrics.json and node_stats.json are refreshed while the run "
        "goes, wall s (what a killed run keeps).",
    )
    cancel_grace_s: float = Field(
        30.0,
        gt=0,
        le=3600,
        description="A stopped run waits for its compute jobs (training, a search) to reach "
        "their next cancellation check; after this many wall seconds it says it is waiting.",
    )


register_section("executive", ExecutiveSettings, "Tick rate and run limits.")

"""Registry of a mission's top-level settings sections.

Each section (``world``, ``robot``, ``cameras``, ``perception``, ``executive`` ...)
belongs to the subsystem that reads it. The subsystem registers a pydantic model
under the section's name; the loader validates the section with it and the JSON
Schema includes it, so a new subsystem adds settings without touching the loader.
"""

from __future__ import annotations

from dataclasses import dataclass

from pydantic import BaseModel, ConfigDict, Field


@dataclass(frozen=True)
class Section:
    name: str
    model: type[BaseModel]
    description: str
    owner: str


_SECTIONS: dict[str, Section] = {}


def register_section(name: str, model: type[BaseModel], description: str) -> type[BaseModel]:
    _SECTIONS[name] = Section(name, model, description, model.__module__)
    return model


def sections() -> dict[str, Section]:
    _ensure_builtin_sections()
    return dict(_SECTIONS)


def _ensure_builtin_sections() -> None:
    # Importing a subsystem's config module registers its section(s).
    import pogs_bt.motion.config
    import pogs_bt.world  # noqa: F401


class ExecutiveSettings(BaseModel):
    """How the executive ticks the tree."""

    model_config = ConfigDict(extra="forbid")

    rate_hz: float = Field(20.0, gt=0, le=1000, description="Tick rate, Hz (mission clock).")
    max_duration_s: float | None = Field(
        None, gt=0, description="Fail the run after this many seconds of mission time."
    )
    max_ticks: int | None = Field(None, ge=1, description="Fail the run after this many ticks.")
    cancel_grace_s: float = Field(
        30.0,
        gt=0,
        description="A stopped run waits for its compute jobs (training, a search) to reach "
        "their next cancellation check; after this many wall seconds it says it is waiting.",
    )


register_section("executive", ExecutiveSettings, "Tick rate and run limits.")

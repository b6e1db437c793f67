"""The tracker's settings (:class:`~pogs_bt.perception.tracking.tracker.Tracker`).

One group of settings per owner (the fit, its loss, object states, the search, turn
searches, rest and support, close looks, appearance), each field with one line of
meaning and unit (``metadata["doc"]``, read by :func:`setting_docs` and by the ``track``
behaviour, whose ``settings:`` takes any of them from a mission). :class:`TrackerConfig`
is all of them, flat, as the tracker reads them; a part that reads only its own group
takes that group (:class:`RestSettings` for the object relations). The measurements
behind the defaults are in bench/RESULTS.md. Plain dataclasses: tracking imports no
pydantic, so it runs on a bare GPU machine; missions validate these through the
behaviour.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Literal


def setting(default: Any, doc: str, ge: float = 0.0, le: float | None = None) -> Any:
    """A field with its default, its one-line description and, for a number, the range
    a mission may set it in (``ge``..``le``; numbers are never negative here)."""
    return dataclasses.field(default=default, metadata={"doc": doc, "ge": ge, "le": le})


@dataclass
class FitSettings:
    """The frame's pose fit: the optimiser, the warm start, catching up with a
    moving object, holding a still one
    (:class:`~pogs_bt.perception.tracking.tracker.Tracker`,
    :class:`~pogs_bt.perception.tracking.pose_fit.PoseFitter`)."""

    iterations: int = setting(8, "Optimiser (Adam) steps per frame.", ge=1, le=100)
    lr_rot: float = setting(0.02, "Rotation step at a frame's first iteration, rad.", ge=0, le=1)
    lr_trans: float = setting(
        0.006, "Translation step at a frame's first iteration, m.", ge=0, le=1
    )
    lr_decay: float = setting(
        0.3, "Step size at a frame's last iteration, of its first.", ge=0, le=1
    )
    extrapolate: float = setting(
        1.0, "Fraction of the last frame's motion to continue.", ge=0, le=2
    )
    width: int = setting(160, "Tracking image width (the feature map's), px.", ge=32, le=1280)
    max_gaussians: int = setting(
        600, "Gaussians rendered per object (the most opaque).", ge=1, le=100000
    )
    catch_up_iterations: int = setting(
        8,
        "Extra iterations on a frame after an object not held was seen moving (0: never).",
        ge=0,
        le=100,
    )
    catch_up_gain: float = setting(
        0.05, "Seen moving: fitted at least this much better (confidence) than at rest."
    )
    hold_still: bool = setting(
        True, "Keep an unpushed object's last pose where the frame's fit explains it worse."
    )
    hold_margin: float = setting(0.0, "How much worse (confidence) before a pose is held.")
    seed: int = setting(0, "Seed of the tracker's random choices (search samples).")


@dataclass
class LossSettings:
    """The fit's loss and the renderer behind it
    (:mod:`~pogs_bt.perception.tracking.pose_fit`,
    :mod:`~pogs_bt.perception.tracking.render_loss`)."""

    feature_weight: float = setting(1.0, "Weight of the feature (DINO) term in the loss.")
    depth_weight: float = setting(0.3, "Weight of the stereo-depth term in the loss.")
    depth_scale: float = setting(
        0.01, "Geman-McClure scale of depth residuals, m: far larger ones stop pulling."
    )
    layer: int = setting(
        128, "Torch rasteriser pass depth (Gaussians per tile per pass).", ge=1, le=4096
    )
    backend: Literal["auto", "gsplat", "torch"] = setting(
        "auto", "Rasteriser: auto is gsplat on CUDA where it imports, else torch."
    )
    compile: bool = setting(
        False, "torch.compile the tensor maths around the rasteriser (CUDA only)."
    )
    compile_mode: Literal["default", "reduce-overhead", "max-autotune"] = setting(
        "default", "torch.compile mode ('reduce-overhead' fails: see bench/RESULTS.md)."
    )
    fused_loss: bool = setting(
        True, "On CUDA, the loss and its gradient as two Triton kernels where Triton imports."
    )


@dataclass
class StateSettings:
    """When an object is tracking, uncertain or lost (the tracker's object states)."""

    depth_tolerance: float = setting(0.02, "A pixel's depth agrees within this, m.")
    confident: float = setting(0.4, "Confidence at or above this: tracking.")
    lost_below: float = setting(0.3, "Confidence below this for lost_after frames: lost.")
    lost_after: int = setting(3, "Frames in a row under lost_below before lost.", ge=1, le=10000)
    min_visible: float = setting(
        0.15, "Less of the object than this in view: uncertain, its pose held."
    )
    reference_full: float = setting(
        0.6, "A reference confidence at or above this keeps the thresholds as set."
    )
    reference_floor: float = setting(
        0.5, "Thresholds scale down with a lower reference, to this fraction at most."
    )


@dataclass
class SearchSettings:
    """The search for lost objects and what a touch refuted
    (:class:`~pogs_bt.perception.tracking.search.ObjectSearch`,
    :class:`~pogs_bt.perception.tracking.refutations.Refutations`)."""

    relocalize_yaws: int = setting(12, "Yaws tried at each candidate place.", ge=1, le=72)
    relocalize_candidates: int = setting(
        6, "Candidate places (clusters of free points).", ge=1, le=50
    )
    relocalize_refine: int = setting(
        6, "Hypotheses refined (distinct places or yaws).", ge=1, le=50
    )
    relocalize_shift: float = setting(
        0.06, "A hypothesis is scored at its best xy shift up to this, m."
    )
    relocalize_shift_step: float = setting(0.02, "Step of those shifts, m.")
    relocalize_iterations: int = setting(20, "Optimiser steps refining a hypothesis.", ge=1, le=200)
    accept_relocalized: float = setting(0.35, "A search result needs this confidence ...")
    accept_of_reference: float = setting(
        0.6, "... and this fraction of the object's reference confidence."
    )
    relocalize_margin: float = setting(
        0.1, "A search replaces a pose still held only when this much more confident."
    )
    contest_feature_weight: float = setting(
        0.5, "In a contest the margin shrinks by this times the feature gain over it."
    )
    relocalize_tie: float = setting(
        0.02, "Results ranked this close (confidence): the better features win."
    )
    defend_refine: int = setting(
        3, "Turns of a contested estimate refined in its defence.", ge=0, le=20
    )
    claim_of_reference: float = setting(
        0.8, "An estimate under this fraction of its reference claims no search points."
    )
    search_claimed_when_refuted: bool = setting(
        True, "An object refuted lately is searched for on every point, claimed or not."
    )
    relocalize_distance_cost: float = setting(
        0.4, "Search results lose this much confidence per metre from the last estimate."
    )
    refuted_radius: float = setting(
        0.06, "A place refuted by touch is not searched again within this radius, m ..."
    )
    refuted_for_s: float = setting(60.0, "... for this long, s of tracker time ...")
    refuted_yaw_deg: float = setting(8.0, "... nor a pose within this yaw of it, deg.")


@dataclass
class TurnSettings:
    """The tracker's searches over turns: about the grip axis for a held object,
    about world up for one on the table."""

    turn_search_below: float = setting(
        0.85, "A held object under this fraction of its reference: turns are searched."
    )
    turn_search_deg: tuple[float, ...] = setting(
        (10.0, 20.0, 30.0, 45.0), "Turns about the grip axis tried, both ways, deg."
    )
    turn_refine: int = setting(2, "Best-scoring turns refined.", ge=0, le=20)
    turn_margin: float = setting(
        0.05, "A turn replaces the followed pose when this much more confident."
    )
    yaw_search: bool = setting(True, "The same search about world up for objects not held.")
    chronic_below: float = setting(
        0.7, "A fit under this fraction of the reference for a while ..."
    )
    chronic_every: int = setting(5, "... is searched every this many frames ...", ge=1, le=10000)
    chronic_deg: tuple[float, ...] = setting(
        (90.0, 135.0, 180.0), "... over these turns about up too, deg ..."
    )
    upright_deg: float = setting(
        15.0, "... for an object standing within this of its scanned tilt, deg."
    )


@dataclass
class RestSettings:
    """Objects at rest and on each other (the tracker,
    :class:`~pogs_bt.perception.tracking.relations.ObjectRelations`)."""

    keep_upright: bool = setting(
        True, "An object at rest, tilted under upright_snap_deg, stands as scanned."
    )
    upright_snap_deg: float = setting(25.0, "Tilt under which a resting object stands, deg.")
    rest_motion: float = setting(0.01, "Moved less than this in a frame: at rest, m.")
    support_tolerance: float = setting(
        0.03, "A searched-for object's bottom within this of a support below it, m."
    )
    inside_step: float = setting(
        0.006, "Two estimates in one place unless one stands this much higher, m."
    )
    rest_radius: float = setting(
        0.05, "An object put on another rests there until either moves this far, m."
    )


@dataclass
class CloseLookSettings:
    """The wrist camera's close looks
    (:class:`~pogs_bt.perception.tracking.close_look.CloseLook`)."""

    refine_half_turn: bool = setting(True, "A close look also tries each object half turned.")
    refine_standing: bool = setting(
        True, "A close look refines a standing object levelled, turned about up alone."
    )
    half_turn_margin: float = setting(
        0.03, "A half-turned candidate is taken this much more confident."
    )
    half_turn_iterations: int = setting(
        40, "Optimiser steps refining a half-turned candidate.", ge=1, le=200
    )
    half_turn_feature_slack: float = setting(
        0.015, "Its feature gain: at least the estimate's less this."
    )
    half_turn_level_tilted: bool = setting(
        True, "A tilted estimate is stood up before its half turn (else left alone)."
    )
    half_turn_max_dz: float = setting(
        0.02, "A half turn about up stands within this of the estimate's height, m."
    )
    half_turn_shift: bool = setting(
        True, "The half-turned candidate starts at the cheap score's best shift."
    )


@dataclass
class EvidenceSettings:
    """Appearance as evidence against a pose (the tracker)."""

    feature_evidence_min: float = setting(
        0.3, "Objects whose features explained their pixels this well at the start ..."
    )
    features_of_reference: float = setting(
        0.25, "... are not at a pose whose features explain them under this fraction."
    )


@dataclass
class TrackerConfig(
    EvidenceSettings,
    CloseLookSettings,
    RestSettings,
    TurnSettings,
    SearchSettings,
    StateSettings,
    LossSettings,
    FitSettings,
):
    """Every setting of the tracker, one group per owner (the bases, listed last to
    first so the fields keep the order above): a mission sets any of them by name under
    ``track: {settings: {...}}``."""


def setting_docs() -> dict[str, str]:
    """Each setting's one-line description, by name."""
    return {f.name: f.metadata["doc"] for f in dataclasses.fields(TrackerConfig)}

"""Multi-object 6-DoF tracking by pose optimisation against rendered features and depth.

Every object of the scene model is a group of Gaussians with its own pose
``T_world_obj`` (its frame from the scan, moved). For each frame:

1. warm start: each pose continues its last motion (constant velocity);
2. render all tracked objects together (so they occlude each other) over a cached render
   of the static background, at the feature map's resolution: features, depth, and one
   weight channel per object;
3. Adam on a small pose update per object (rotation vector and translation, in the
   object's frame) against the observed frame: per-pixel L2 of the feature difference
   (the paper's DINO term) plus a robust (Geman-McClure) depth term on stereo depth,
   which the published POGS tracker leaves out after initialisation (more iterations in
   a frame after an object was seen moving: :meth:`Tracker._catch_up`);
4. confidence from evidence (:meth:`PoseFitter.assess`), and a state per object.

Re-localisation (:meth:`Tracker.relocalize`, by
:class:`~pogs_bt.perception.tracking.search.ObjectSearch`) replaces the published
code's "object left ROI" error: candidate positions from depth points above the table,
inside the scanned workspace, that no tracked object explains, a full circle of yaw
hypotheses scored cheaply by projecting the object's Gaussians into the observed depth
and features, then the best few refined with the same optimiser; never where another
tracked object is. A close look from another camera before acting
(:meth:`Tracker.refine`, :class:`~pogs_bt.perception.tracking.close_look.CloseLook`)
refines named objects there, standing, and tries them half turned.

Pixels the caller marks as not showing objects (the robot, drawn from its joint angles:
:mod:`pogs_bt.perception.self_filter`) carry no evidence. A hint (the held object moves
with the arm) is the warm start; when it ends the object starts at rest. When an
object's fit falls well below its reference, turns about one axis are tried (scored
cheaply, the best two refined): the grip axis for a held tool (:class:`Hint`), world up
for an object on the table; the optimiser alone follows a few degrees a frame and
settles in a local minimum after a quick 30-degree turn. A place that touch refuted (a
grasp closed on nothing there, :meth:`Tracker.refute`) is not searched for a while.
Confidence thresholds scale with each object's confidence at the start (its
reference), and two estimates in one place lose the fresher one.

This module is the per-frame policy and the objects' states; the rendering, fitting and evidence are
:class:`~pogs_bt.perception.tracking.pose_fit.PoseFitter`'s, each object's shape
:class:`~pogs_bt.perception.tracking.object_shapes.ObjectShapes`', how two objects stand
:class:`~pogs_bt.perception.tracking.relations.ObjectRelations`', what touch refuted
:class:`~pogs_bt.perception.tracking.refutations.Refutations`', the frame's preparation
:func:`~pogs_bt.perception.tracking.observation.prepare_observation`'s, the settings
:class:`~pogs_bt.perception.tracking.config.TrackerConfig`.

torch + numpy + OpenCV only (runs on a bare GPU machine and in worker processes).
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from pogs_bt.geometry import exp_so3, extrapolate, turn_about
from pogs_bt.perception.tracking.close_look import CloseLook
from pogs_bt.perception.tracking.config import TrackerConfig
from pogs_bt.perception.tracking.object_shapes import ObjectShapes
from pogs_bt.perception.tracking.observation import Observation, prepare_observation
from pogs_bt.perception.tracking.pose_fit import PoseFitter
from pogs_bt.perception.tracking.refutations import Refutations
from pogs_bt.perception.tracking.relations import ObjectRelations
from pogs_bt.perception.tracking.search import ObjectSearch
from pogs_bt.perception.tracking.track import LOST, TRACKING, UNCERTAIN, Hint, ObjectTrack

__all__ = [
    "LOST",
    "TRACKING",
    "UNCERTAIN",
    "Hint",
    "ObjectTrack",
    "Observation",
    "Tracker",
    "TrackerConfig",
]


class Tracker:
    """Tracks every object of a scene model from one camera."""

    def __init__(
        self, model: Any, config: TrackerConfig | None = None, names: list[str] | None = None
    ):
        self.model = model
        self.cfg = config or TrackerConfig()
        self.device = model.splat.device
        objects = [o for o in model.objects if names is None or o.name in names]
        if not objects:
            raise ValueError("nothing to track: the scene model has no objects")
        self.tracks = [
            ObjectTrack(o.name, o.id, o.T_world_obj.copy(), o.T_world_obj.copy()) for o in objects
        ]
        self.fit = PoseFitter(model, objects, self.cfg)
        self.G = self.fit.G
        self.T0 = self.fit.T0  # the scan poses
        self.shapes = ObjectShapes.of(model, objects, self.T0, self.cfg.seed)
        self.hinted: set[str] = set()  # objects given a hint on the last step: held
        self.turns_found = 0  # objects found turned by the turn search (_turn_search)
        self.holds = 0  # object-frames kept at the last pose (hold_still)
        self.catch_ups = 0  # frames given more iterations (_catch_up)
        self._in_motion: set[int] = set()  # objects seen moving in the last frame (_catch_up)
        self._turned: set[int] = set()  # ... on this step
        self._frames = 0  # steps so far
        self._start_source = ""  # the camera the tracker started on (see _same_view)
        self.refutations = Refutations(self.cfg.refuted_for_s)  # see refute
        self.relations = ObjectRelations(self.shapes, self.cfg, model.table_z)
        # the scanned workspace (xy of the model's opaque Gaussians, 2nd-98th percentile,
        # 5 cm margin): a search looks for objects there, not on the robot or the floor
        lo, hi = model.extent_xy(2.0)
        self.search = ObjectSearch(  # see relocalize
            self.tracks,
            self.T0,
            self.fit,
            self.shapes,
            self.relations,
            self.refutations,
            self.cfg,
            model.table_z,
            (lo - 0.05, hi + 0.05),
            held=lambda: self.hinted,
            unlike=self.unlike,
        )
        self.close_look = CloseLook(  # see refine
            self.tracks,
            self.fit,
            self.shapes,
            self.cfg,
            held=lambda: self.hinted,
            unlike=self.unlike,
            upright=self.upright,
        )
        self.timings: list[float] = []

    def observe(
        self,
        frame: Any,
        depth: np.ndarray,
        t: float | None = None,
        exclude: np.ndarray | None = None,
    ) -> Observation:
        """Prepare a StereoFrame (and its depth) at the tracking resolution
        (:func:`~pogs_bt.perception.tracking.observation.prepare_observation`).

        ``exclude``: pixels (frame resolution) that show no object, e.g. the robot
        itself; they carry no evidence (no depth, no features, not foreground).
        """
        return prepare_observation(
            self.model, frame, depth, self.cfg.width, self.device, t, exclude
        )

    # --- the per-frame step ---------------------------------------------------------------
    def step(
        self, obs: Observation, hints: dict[str, np.ndarray] | None = None
    ) -> list[ObjectTrack]:
        """One frame. ``hints``: predicted poses (4x4 or :class:`Hint`) that beat constant
        velocity (an object held in the gripper moves with the arm), used as the warm
        start; a hint with a turn axis whose fit degrades gets a turn search."""
        t0 = time.perf_counter()
        c = self.cfg
        hints = {
            n: h if isinstance(h, Hint) else Hint(np.asarray(h, float))
            for n, h in (hints or {}).items()
        }
        for tr in self.tracks:
            if tr.name in hints and tr.state == LOST:  # a hint is evidence of where it is
                tr.state, tr.low_frames = UNCERTAIN, 0
                tr.recoveries += 1
            if tr.name in self.hinted and tr.name not in hints:
                # the hint ended: the gripper let go, and what it put down is at rest. Its
                # last motion was the arm's (lowering it), not one to continue.
                tr.T_prev = tr.T_world_obj
        self.hinted = set(hints)
        for g, tr in enumerate(self.tracks):
            # picked up: no longer resting where it was put (the hint that comes with the
            # put-down itself, in the same step as the news, does not count)
            if tr.name in hints and g not in self.relations.news:
                self.relations.picked_up(g)
        self.relations.news.clear()
        moving = [g for g, tr in enumerate(self.tracks) if tr.state != LOST]
        guess = []
        for tr in self.tracks:
            if tr.name in hints:
                guess.append(hints[tr.name].T_world_obj)
            elif tr.state == TRACKING and c.extrapolate > 0:
                guess.append(extrapolate(tr.T_prev, tr.T_world_obj, c.extrapolate))
            else:
                guess.append(tr.T_world_obj)
        iterations = c.iterations + self._catch_up(moving, hints)
        poses, _ = self.fit.optimise(obs, guess, moving, iterations) if moving else (guess, 0.0)
        if c.keep_upright:
            for g in moving:
                if self.tracks[g].name not in hints:
                    poses[g] = self.settled(g, poses[g], self.tracks[g].T_world_obj)
        free = (
            [
                g
                for g in moving
                if self.tracks[g].name not in hints and self.tracks[g].state == TRACKING
            ]
            if c.hold_still
            else []
        )
        last = [t.T_world_obj for t in self.tracks]
        if free:  # the fit and the last poses judged in one batch
            evidence, held = self.fit.assess_sets(obs, [poses, last])
            self.hold_still(poses, evidence, held, free, last)
            self._in_motion = self.seen_moving(poses, evidence, held, free, last)
        else:
            evidence = self.fit.assess(obs, poses)
            self._in_motion = set()
        for g in moving:  # too little in sight to trust a fit: keep the prediction
            if evidence[g]["visible"] < c.min_visible:
                poses[g] = guess[g]
        self._frames += 1
        self._turned = set()
        for g in moving:
            hint = hints.get(self.tracks[g].name)
            if hint is not None and hint.axis is not None:
                self._turn_search(obs, g, poses, evidence, hint)
            elif (
                hint is None
                and c.yaw_search
                and self.tracks[g].state != LOST
                and self.upright(g, poses[g])
            ):
                up = Hint(poses[g], pivot=poses[g][:3, 3].copy(), axis=np.array([0.0, 0.0, 1.0]))
                self._turn_search(obs, g, poses, evidence, up, whole_circle=True)
        for g, tr in enumerate(self.tracks):
            if g in moving:
                # a turn found by the search is where the object is, not a motion to
                # continue (most of the jump is catching up with what the optimiser missed)
                turned = g in self._turned
                tr.T_prev, tr.T_world_obj = (poses[g] if turned else tr.T_world_obj), poses[g]
            self.update_state(tr, evidence[g], obs.t, self._same_view(obs))
            tr.steady = tr.steady + 1 if tr.state != LOST else 0
            tr.recent = tr.confidence if tr.steady <= 1 else 0.8 * tr.recent + 0.2 * tr.confidence
        self._resolve_overlaps()
        self.timings.append(time.perf_counter() - t0)
        return self.tracks

    def _catch_up(self, moving: list[int], hints: dict[str, Hint]) -> int:
        """Extra iterations for this frame (``catch_up_iterations``, else 0) after an object
        not held was seen moving (:meth:`seen_moving`): constant velocity lags an object a
        person speeds up, and at the frame's usual iterations the fit falls further behind
        each frame. A frame where nothing moved pays nothing.

        Measured (bench tier1, seed 0, the trained iron_shelf model): a person carried the
        jigsaw 34 cm in 2.6 s, 5 cm up (3.9 cm and 5 degrees a frame at 5 Hz); with 8
        iterations the estimate fell 2.3 -> 6 cm behind in four frames and was lost, and
        searches (each 3-4 s on the 2 cores) found nothing until it was put down: a search
        takes no object in the air (:meth:`ObjectSearch.supported`). With 16 on every
        frame it was followed within 1.7 cm."""
        c = self.cfg
        if c.catch_up_iterations <= 0:
            return 0
        if any(g in self._in_motion and self.tracks[g].name not in hints for g in moving):
            self.catch_ups += 1
            return c.catch_up_iterations
        return 0

    def seen_moving(
        self,
        poses: list[np.ndarray],
        evidence: list[dict[str, float]],
        held: list[dict[str, float]],
        free: list[int],
        last: list[np.ndarray],
    ) -> set[int]:
        """Of the objects judged for holding still (``free``), those this frame's fit moved
        ``rest_motion`` or more *and* explains clearly better than their last pose
        (``catch_up_gain`` of confidence): what a person moves fits its old pose worse at
        once (the jigsaw carried: 0.07-0.09 better; the iron slid: 0.14-0.3). A fit that
        wanders about a poorly explained object at rest gains a few hundredths; with the
        motion alone as the sign, the extra iterations moved it further and kept it
        wandering (bench tier1 seed 3: the iron settled 13 degrees off, 2 without)."""
        c = self.cfg
        return {
            g
            for g in free
            if np.linalg.norm(poses[g][:3, 3] - last[g][:3, 3]) >= c.rest_motion
            and evidence[g]["confidence"] >= held[g]["confidence"] + c.catch_up_gain
        }

    def hold_still(
        self,
        poses: list[np.ndarray],
        evidence: list[dict[str, float]],
        held: list[dict[str, float]],
        candidates: list[int],
        last: list[np.ndarray],
    ) -> None:
        """Keep an object's last pose where the frame's fit is no better there.

        Measured in the quickstart (trained model): the shelf, which nothing touched, was
        tracked 10-35 degrees and 2-8 cm off over 30 s while its confidence fell from 0.49
        to 0.41: each frame's optimiser steps (a loss that favours slightly wrong poses of
        a poorly explained object, the arm hiding part of it) were taken, and constant
        velocity carried them on. Judged on the frame itself, by the confidence (what the
        thresholds are calibrated on) at the last pose against the new one: an object a
        person moves fits its last pose worse at once, so it is followed; a still one is
        held, and its velocity becomes zero. At the start ``last`` is the scan pose: the
        20-iteration first fit had moved the untouched shelf 2.2 cm. ``held``: the
        evidence at ``last``. Updates ``poses`` and ``evidence`` in place.
        """
        for g in candidates:
            if evidence[g]["confidence"] < held[g]["confidence"] - self.cfg.hold_margin:
                poses[g], evidence[g] = last[g], held[g]
                self.holds += 1

    def settled(self, g: int, T: np.ndarray, last: np.ndarray) -> np.ndarray:
        """An object at rest (moved under ``rest_motion`` since the last frame) and
        tilted less than ``upright_snap_deg`` from how it was scanned stands as scanned:
        its tilt is put back, about its centre, keeping its yaw. Things at rest stand on
        their base; a small tilt is the optimiser's (seen: a trained shoe tracked 14
        degrees tilted and 1 cm sunk for 15 s, and every grasp planned on it, eleven,
        closed on air). One moving (a person carrying it tilted) is left as fitted."""
        c = self.cfg
        if np.linalg.norm(T[:3, 3] - last[:3, 3]) >= c.rest_motion:
            return T
        if self.shapes.up_cos(g, T) < math.cos(math.radians(c.upright_snap_deg)):
            return T
        return self.shapes.levelled(g, T)

    def upright(self, g: int, T: np.ndarray) -> bool:
        """Does object g stand as it was scanned (its up axis within ``upright_deg``)? A
        turn about world up is how a person moves an object on the table; one lifted and
        tilted (tier 2) turns about anything, and a yaw search there made things worse
        (bench tier2, seed 0: 6.4 -> 18.5 degrees)."""
        cos = self.shapes.up_cos(g, T)
        return cos >= math.cos(math.radians(self.cfg.upright_deg))

    def _turn_search(
        self,
        obs: Observation,
        g: int,
        poses: list[np.ndarray],
        evidence: list[dict[str, float]],
        hint: Hint,
        whole_circle: bool = False,
    ) -> None:
        """An object's fit dropped (below ``turn_search_below`` of its reference and of
        its recent level): try it turned about the hint's axis (a held tool: the grip).

        Measured in the servo mission: the drill turned 30 degrees in the fingers within
        0.8 s, the optimiser followed 5-10 degrees of it and settled in a local minimum
        (confidence 0.45 against 0.70 before the turn) for seconds, or drifted to 55
        degrees. The turns are scored cheaply (:meth:`PoseFitter.score`), the best few refined like
        a frame and assessed; the best replaces the followed pose only when clearly more
        confident. Updates ``poses[g]`` and ``evidence[g]`` in place.
        """
        c = self.cfg
        ev = evidence[g]
        tr = self.tracks[g]
        if ev["visible"] < c.min_visible:
            return
        level = min(tr.reference, tr.recent) if tr.steady > 1 else tr.reference
        sudden = ev["confidence"] < c.turn_search_below * level
        # long below its reference (a quick turn left it at a wrong yaw it then followed:
        # seen 90-170 degrees off at 0.45 against a reference of 0.8): the whole circle,
        # every few frames
        chronic = (
            whole_circle  # not for a tool in the fingers: it slips by a few tens of degrees
            and ev["confidence"] < c.chronic_below * tr.reference
            and self._frames - tr.searched_at >= c.chronic_every
        )
        if not (sudden or chronic):
            return
        tr.searched_at = self._frames
        angles = c.turn_search_deg + (c.chronic_deg if chronic else ())
        axis = np.asarray(hint.axis, float)
        axis = axis / (np.linalg.norm(axis) + 1e-12)
        pivot = np.asarray(hint.pivot if hint.pivot is not None else poses[g][:3, 3], float)
        hyps = []
        for deg in angles:
            for sign in (1.0, -1.0):
                T = turn_about(pivot, exp_so3(axis * math.radians(sign * deg))) @ poses[g]
                hyps.append((self.fit.score(obs, g, T), T, deg))
        hyps.sort(key=lambda h: -h[0])
        best_conf, best = ev["confidence"] + c.turn_margin, None
        for _, T, deg in hyps[: c.turn_refine]:
            trial = list(poses)
            trial[g] = T
            refined, _ = self.fit.optimise(obs, trial, [g], c.iterations)
            trial_ev = self.fit.assess(obs, refined)[g]
            # a box turned half around fills the same depth and silhouette: only its
            # features (a picture on a lid) tell, and a half-turned pose can score a few
            # hundredths higher on depth: a large turn must not explain them worse.
            large = bool(c.chronic_deg) and deg >= min(c.chronic_deg)
            if large and trial_ev["features"] < ev["features"]:
                continue
            if trial_ev["confidence"] > best_conf:
                best_conf, best = trial_ev["confidence"], (refined[g], trial_ev)
        if best is not None:
            poses[g], evidence[g] = best
            self.turns_found += 1
            self._turned.add(g)

    def rests_on(self, name: str, other: str, T_world_obj: np.ndarray | None = None) -> None:
        """The robot put ``name`` on or in ``other`` (at ``T_world_obj``, default: where
        it is tracked): not 'one place' while both stay about where they were then
        (:meth:`ObjectRelations.put_on`)."""
        g, h = self.tracks.index(self.track(name)), self.tracks.index(self.track(other))
        T_g = self.tracks[g].T_world_obj if T_world_obj is None else np.asarray(T_world_obj)
        self.relations.put_on(g, T_g, h, self.tracks[h].T_world_obj)

    def _resolve_overlaps(self) -> None:
        """Two solid objects cannot be in one place. When two estimates overlap, one has
        slid onto the other's points (an object the tracker could not follow latches
        onto its neighbour): it is declared lost, so a search runs. The suspect is the
        one tracked for fewer frames since it was last found (a fresh search result
        yields to an object followed all along), else the less confident."""
        live = [g for g, tr in enumerate(self.tracks) if tr.state != LOST]
        for i, g in enumerate(live):
            for h in live[i + 1 :]:
                a, b = self.tracks[g], self.tracks[h]
                if LOST in (a.state, b.state):
                    continue
                if not self.relations.overlap(g, a.T_world_obj, h, b.T_world_obj):
                    continue
                if a.steady != b.steady:
                    worse = a if a.steady < b.steady else b
                else:
                    worse = a if a.confidence < b.confidence else b
                worse.state, worse.low_frames, worse.steady = LOST, 0, 0
                worse.losses += 1

    def update_state(
        self, tr: ObjectTrack, ev: dict[str, float], t: float, appearance: bool = True
    ) -> None:
        """Take a frame's evidence (:meth:`PoseFitter.assess`) at time ``t`` (s) as the
        track's, and move its state: tracking where confident (:meth:`thresholds`),
        uncertain, lost after ``lost_after`` poor frames; out of sight it holds still.
        ``appearance``: the frame is from the camera the references were set in, so the
        features may refute a pose (see :meth:`unlike`)."""
        c = self.cfg
        tr.evidence, tr.confidence, tr.t = ev, ev["confidence"], t
        if tr.state == LOST:
            return
        if ev["visible"] < c.min_visible:
            tr.state, tr.low_frames = UNCERTAIN, 0
            tr.T_prev = tr.T_world_obj  # hold still while out of sight
            return
        confident, lost_below = self.thresholds(tr)
        unlike = appearance and tr.name not in self.hinted and self._appearance_refutes(tr, ev)
        if tr.confidence >= confident and not unlike:
            tr.state, tr.low_frames = TRACKING, 0
        elif tr.confidence < lost_below or unlike:
            tr.low_frames += 1
            tr.state = LOST if tr.low_frames >= c.lost_after else UNCERTAIN
            if tr.state == LOST:
                tr.losses += 1
        else:
            tr.state, tr.low_frames = UNCERTAIN, 0

    def _same_view(self, obs: Observation) -> bool:
        """Is ``obs`` from the camera the tracker started on (where the references were
        set)? Appearance differs by view: the shelf seen from the wrist camera 42 cm
        above it explained its pixels no better than the table (feature gain 0.00, 0.58
        from the static camera)."""
        return obs.source == self._start_source

    def unlike(self, tr: ObjectTrack, ev: dict[str, float], obs: Observation) -> bool:
        """Does this pose's appearance say it is not the object? In a frame of the
        starting camera (:meth:`_same_view`), its features explain its pixels under
        ``features_of_reference`` of how well they did at the start, for an object whose
        features did explain it then (``feature_evidence_min``; a model whose features
        never do, e.g. one of the earlier ``colour_gradient`` encoder, is judged by
        geometry alone).

        Geometry alone can take a look-alike: a lost jigsaw can be found inside the
        shelf's footprint, its front face on the shelf's legs, at a confidence not far
        under the truth's, and kept there as `tracking`; with a colour_texture model its
        features explain nothing there (feature gain 0.00) and 0.4-0.7 at the true pose
        turned any way (bench/RESULTS.md, 2026-12-18, eighth session)."""
        return self._same_view(obs) and self._appearance_refutes(tr, ev)

    def _appearance_refutes(self, tr: ObjectTrack, ev: dict[str, float]) -> bool:
        """The feature test of :meth:`unlike`, for a frame of the starting camera."""
        c = self.cfg
        return (
            tr.reference_features >= c.feature_evidence_min
            and ev.get("features", 1.0) < c.features_of_reference * tr.reference_features
        )

    def thresholds(self, tr: ObjectTrack) -> tuple[float, float]:
        """(confident, lost_below) for this object, scaled by its reference confidence.

        Confidence measures agreement with stereo depth and silhouette, and some objects
        never agree as well as others even at their true pose (measured: a trained shelf
        model 0.37, the iron beside it 0.79); fixed thresholds would call the shelf lost
        forever, or let a search move it to a wrong pose that scores a little higher.
        """
        c = self.cfg
        scale = min(1.0, max(c.reference_floor, tr.reference / c.reference_full))
        return c.confident * scale, c.lost_below * scale

    def relocalize(self, obs: Observation, names: list[str] | None = None) -> dict[str, bool]:
        """Global search for the named (default: lost) objects; True where found and taken
        (:meth:`ObjectSearch.run`)."""
        return self.search.run(obs, names)

    def refine(self, obs: Observation, names: list[str]) -> dict[str, bool]:
        """A close look at the named objects from another camera before acting: True
        where the refined pose is taken (:meth:`CloseLook.run`)."""
        return self.close_look.run(obs, names)

    def refute(
        self,
        name: str,
        where: np.ndarray,
        t: float,
        radius: float | None = None,
        yaw_deg: float | None = None,
    ) -> None:
        """Touch says the object is not at ``where`` (a grasp planned on it there closed
        on nothing; a 4x4 pose refutes that pose, a point the place): a search does not
        put it back within ``refuted_radius`` of that place for ``refuted_for_s``
        (:class:`Refutations`), and if it is still tracked there it is lost. Tracked
        somewhere else by now (it was moved while the arm reached): only the place is
        remembered."""
        c = self.cfg
        tr = self.track(name)
        self.refutations.add(
            name,
            where,
            t,
            c.refuted_radius if radius is None else radius,
            c.refuted_yaw_deg if yaw_deg is None else yaw_deg,
        )
        if tr.state != LOST and self.refutations.refutes(name, tr.T_world_obj, t):
            tr.state, tr.low_frames, tr.steady = LOST, 0, 0
            tr.losses += 1

    def start(self, obs: Observation) -> dict[str, bool]:
        """First frame: refine from the scan poses; search for every object that does not
        fit there (moved since the scan: up to any yaw, anywhere on the table)."""
        for tr in self.tracks:
            tr.state = UNCERTAIN
        self._start_source = obs.source
        poses, _ = self.fit.optimise(
            obs,
            [t.T_world_obj for t in self.tracks],
            list(range(self.G)),
            self.cfg.relocalize_iterations,
        )
        if self.cfg.hold_still:  # where the scan pose explains the frame as well, it stands
            scan = [T.copy() for T in self.T0]
            ev, held = self.fit.assess_sets(obs, [poses, scan])
            self.hold_still(poses, ev, held, list(range(self.G)), scan)
        else:
            ev = self.fit.assess(obs, poses)
        misfit = []
        for g, tr in enumerate(self.tracks):
            tr.T_world_obj = tr.T_prev = poses[g]
            tr.evidence, tr.confidence, tr.t = ev[g], ev[g]["confidence"], obs.t
            # objects are where they were scanned unless the evidence says otherwise: a
            # fit that is not poor is kept, and sets the object's reference confidence
            if ev[g]["visible"] < self.cfg.min_visible:
                tr.state = UNCERTAIN  # out of sight: where it was scanned until seen
                tr.T_world_obj = tr.T_prev = self.T0[g].copy()
            elif ev[g]["confidence"] >= self.cfg.lost_below:
                tr.reference = ev[g]["confidence"]
                tr.reference_features = ev[g]["features"]
                confident, _ = self.thresholds(tr)
                tr.state = TRACKING if tr.confidence >= confident else UNCERTAIN
            else:
                misfit.append(tr.name)
        found = self.relocalize(obs, misfit) if misfit else {}
        for tr in self.tracks:
            if tr.name in found:
                if found[tr.name]:
                    tr.reference = tr.confidence
                    tr.reference_features = tr.evidence["features"]
                else:
                    tr.state = LOST
        return {tr.name: tr.state == TRACKING for tr in self.tracks}

    def object_points(self, name: str) -> np.ndarray:
        """A subsample (up to 400) of the object's Gaussian means in its own frame: its
        shape, for whoever must keep it clear of something (the servo, the table)."""
        return self.shapes.points[self.tracks.index(self.track(name))].copy()

    def track(self, name: str) -> ObjectTrack:
        for tr in self.tracks:
            if tr.name == name:
                return tr
        raise KeyError(f"not tracking '{name}'; tracking: {[t.name for t in self.tracks]}")

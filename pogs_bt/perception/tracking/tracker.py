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
   which the published POGS tracker leaves out after initialisation;
4. confidence from evidence (:meth:`PoseFitter.assess`), and a state per object.

Re-localisation (:meth:`Tracker.relocalize`) replaces the published code's "object left
ROI" error: candidate positions from depth points above the table, inside the scanned
workspace, that no tracked object explains, a full circle of yaw hypotheses scored
cheaply by projecting the object's Gaussians into the observed depth and features, then
the best few refined with the same optimiser; never where another tracked object is.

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

This module is the policy; the rendering, fitting and evidence are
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
import torch

from pogs_bt.perception.tracking.config import TrackerConfig
from pogs_bt.perception.tracking.object_shapes import ObjectShapes
from pogs_bt.perception.tracking.observation import Observation, prepare_observation
from pogs_bt.perception.tracking.pose_fit import PoseFitter
from pogs_bt.perception.tracking.refutations import Refutations
from pogs_bt.perception.tracking.relations import ObjectRelations
from pogs_bt.perception.tracking.se3 import exp_so3, extrapolate, rot_z, turn_about, yaw_of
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
        self._hinted: set[str] = set()  # objects given a hint on the last step
        self.turns_found = 0  # objects found turned by the turn search (_turn_search)
        self.holds = 0  # object-frames kept at the last pose (_hold_still)
        self.half_turns_found = 0  # close looks that found an object half turned
        self.levelled_found = 0  # close looks that stood a tilted estimate up
        self._turned: set[int] = set()  # ... on this step
        self._frames = 0  # steps so far
        self._start_source = ""  # the camera the tracker started on (see _same_view)
        self.refutations = Refutations(self.cfg.refuted_for_s)  # see refute
        self.relations = ObjectRelations(self.shapes, self.cfg, model.table_z)
        # the scanned workspace (xy of the model's opaque Gaussians, 2nd-98th percentile,
        # 5 cm margin): a search looks for objects there, not on the robot or the floor
        lo, hi = model.extent_xy(2.0)
        self._workspace = (lo - 0.05, hi + 0.05)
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
            if tr.name in self._hinted and tr.name not in hints:
                # the hint ended: the gripper let go, and what it put down is at rest. Its
                # last motion was the arm's (lowering it), not one to continue.
                tr.T_prev = tr.T_world_obj
        self._hinted = set(hints)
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
        poses, _ = self.fit.optimise(obs, guess, moving, c.iterations) if moving else (guess, 0.0)
        if c.keep_upright:
            for g in moving:
                if self.tracks[g].name not in hints:
                    poses[g] = self._settled(g, poses[g], self.tracks[g].T_world_obj)
        free = (
            [
                g
                for g in moving
                if self.tracks[g].name not in hints and self.tracks[g].state == TRACKING
            ]
            if c.hold_still
            else []
        )
        if free:  # the fit and the last poses judged in one batch
            last = [t.T_world_obj for t in self.tracks]
            evidence, held = self.fit.assess_sets(obs, [poses, last])
            self._hold_still(poses, evidence, held, free, last)
        else:
            evidence = self.fit.assess(obs, poses)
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
                and self._upright(g, poses[g])
            ):
                up = Hint(poses[g], pivot=poses[g][:3, 3].copy(), axis=np.array([0.0, 0.0, 1.0]))
                self._turn_search(obs, g, poses, evidence, up, whole_circle=True)
        for g, tr in enumerate(self.tracks):
            if g in moving:
                # a turn found by the search is where the object is, not a motion to
                # continue (most of the jump is catching up with what the optimiser missed)
                turned = g in self._turned
                tr.T_prev, tr.T_world_obj = (poses[g] if turned else tr.T_world_obj), poses[g]
            self._update_state(tr, evidence[g], obs.t, self._same_view(obs))
            tr.steady = tr.steady + 1 if tr.state != LOST else 0
            tr.recent = tr.confidence if tr.steady <= 1 else 0.8 * tr.recent + 0.2 * tr.confidence
        self._resolve_overlaps()
        self.timings.append(time.perf_counter() - t0)
        return self.tracks

    def _hold_still(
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

    def _settled(self, g: int, T: np.ndarray, last: np.ndarray) -> np.ndarray:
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

    def _upright(self, g: int, T: np.ndarray) -> bool:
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
            # features (the picture on the jigsaw's lid) tell. Seen: the jigsaw flipped
            # 180 degrees at 0.56 against 0.53. A large turn must not explain them worse.
            large = bool(c.chronic_deg) and deg >= min(c.chronic_deg)
            if large and trial_ev["features"] < ev["features"]:
                continue
            if trial_ev["confidence"] > best_conf:
                best_conf, best = trial_ev["confidence"], (refined[g], trial_ev)
        if best is not None:
            poses[g], evidence[g] = best
            self.turns_found += 1
            self._turned.add(g)

    def _contested(self, g: int, T_g: np.ndarray, h: int, T_h: np.ndarray) -> bool:
        """Does g at T_g dispute h's estimate T_h: one place, or near a weak estimate."""
        if self.relations.overlap(g, T_g, h, T_h):
            return True
        return not self._claims(self.tracks[h]) and self.relations.near(g, T_g, h, T_h)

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

    def _update_state(
        self, tr: ObjectTrack, ev: dict[str, float], t: float, appearance: bool = True
    ) -> None:
        """``appearance``: the frame is from the camera the references were set in, so
        the features may refute a pose (see :meth:`_unlike`)."""
        c = self.cfg
        tr.evidence, tr.confidence, tr.t = ev, ev["confidence"], t
        if tr.state == LOST:
            return
        if ev["visible"] < c.min_visible:
            tr.state, tr.low_frames = UNCERTAIN, 0
            tr.T_prev = tr.T_world_obj  # hold still while out of sight
            return
        confident, lost_below = self.thresholds(tr)
        unlike = appearance and tr.name not in self._hinted and self._appearance_refutes(tr, ev)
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

    def _unlike(self, tr: ObjectTrack, ev: dict[str, float], obs: Observation) -> bool:
        """Does this pose's appearance say it is not the object? In a frame of the
        starting camera (:meth:`_same_view`), its features explain its pixels under
        ``features_of_reference`` of how well they did at the start, for an object whose
        features did explain it then (``feature_evidence_min``; a model whose features
        never do, e.g. one of the earlier ``colour_gradient`` encoder, is judged by
        geometry alone).

        Geometry alone took a look-alike: the jigsaw lost in iron run i21 was found inside
        the shelf's footprint, its front face on the shelf's legs, 50 cm from where it
        stood, at 0.48 confidence (the truth 0.59), and kept there as `tracking` for 60
        s. In a static replay of that layout with a colour_texture model of the scene:
        feature gain 0.00 there, 0.57 at the true pose, 0.43-0.67 at true poses turned
        any way."""
        return self._same_view(obs) and self._appearance_refutes(tr, ev)

    def _appearance_refutes(self, tr: ObjectTrack, ev: dict[str, float]) -> bool:
        """The feature test of :meth:`_unlike`, for a frame of the starting camera."""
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

    # --- re-localisation ---------------------------------------------------------------------
    def _claims(self, tr: ObjectTrack) -> bool:
        """Does this estimate explain its pixels well enough to keep other objects'
        searches off them? Tracking, at ``claim_of_reference`` of its reference or more.

        Seen (shoe run s19): a person put the shoe where the jigsaw had stood; the
        jigsaw's estimate stayed there, explaining the shoe's points at 0.52-0.58 (its
        reference 0.76), still `tracking`; the lost shoe's search left those points out
        as explained and never tried the shoe there, took a wrong place at 0.57, and
        every pick failed. With ``claim_of_reference`` 0.8 a weak estimate's points are
        searched, and that replay finds the shoe (1.5 cm, 0.77); but in iron run i7 the
        iron's estimate, 7 cm and 112 degrees off at 0.44, then left the iron's points to
        the jigsaw's search, which took them at 0.66 without a contest (no overlap with
        the estimate) and the iron's grasp later held the jigsaw: so a hypothesis near a
        weak estimate (footprints touching, :meth:`ObjectRelations.near`) contests it too."""
        return tr.state == TRACKING and tr.confidence >= self.cfg.claim_of_reference * tr.reference

    def _candidates(self, obs: Observation, g: int) -> list[np.ndarray]:
        """Positions where the object may be: its last estimate, then clusters of points
        above the table that no confident estimate explains (:meth:`_claims`), largest
        first (:meth:`_cluster_places`).

        An object refuted lately (:meth:`Refutations.doubted`) is looked for on the claimed points
        too (clusters of all the points, after the free ones: the shelf's and rack's
        would crowd the list; not of the claimed points alone: an estimate that covers
        part of an object splits it in two off-centre clusters): where the free points
        gave a place that touch or a close look then refuted, the object may be under a
        look-alike's estimate. Seen (iron run i10): a person moved the iron and then the
        jigsaw while both were being followed; the jigsaw's search took the iron's new
        place (0.70, claiming it from then on) and the iron's took the jigsaw's; three
        wrist looks did not see the iron there, and every search after them found the
        jigsaw's place again. A hypothesis on claimed points is contested
        (:meth:`_consider`): the claimer is judged at its best."""
        with torch.no_grad():
            r = self.fit.render(obs, [t.T_world_obj for t in self.tracks])
        claimed = torch.zeros_like(obs.above_table)
        for k, tr in enumerate(self.tracks):
            if k != g and self._claims(tr):
                claimed |= r["weights"][..., k] > 0.3
        cands = [self.tracks[g].T_world_obj[:3, 3].copy()]
        cands += self._cluster_places(obs, obs.above_table & ~claimed, g)
        doubted = self.refutations.doubted(self.tracks[g].name, obs.t)
        if self.cfg.search_claimed_when_refuted and doubted:
            for p in self._cluster_places(obs, obs.above_table, g):
                if all(np.linalg.norm(p - q) > 0.02 for q in cands):
                    cands.append(p)
        return cands

    def _cluster_places(self, obs: Observation, mask: torch.Tensor, g: int) -> list[np.ndarray]:
        """Places for object g at the ``relocalize_candidates - 1`` largest clusters of
        the masked points inside the workspace: at the height that puts the object's top
        at the cluster's top (an object on a shelf is found on the shelf), and resting on
        the table too, for a cluster whose top is hidden or belongs to something else."""
        from sklearn.cluster import DBSCAN

        pts = obs.points[mask.cpu().numpy()]
        pts = pts[np.isfinite(pts).all(1)]
        lo, hi = self._workspace
        pts = pts[((pts[:, :2] >= lo) & (pts[:, :2] <= hi)).all(1)]
        if len(pts) < 10:
            return []
        rng = np.random.default_rng(self.cfg.seed)
        if len(pts) > 3000:
            pts = pts[rng.choice(len(pts), 3000, replace=False)]
        lab = DBSCAN(eps=0.02, min_samples=8).fit_predict(pts)
        sizes = [(int((lab == k).sum()), k) for k in set(lab.tolist()) - {-1}]
        top = float(self.shapes.top[g])
        on_table = self.model.table_z - self.shapes.bottom[g]
        places = []
        for _, k in sorted(sizes, reverse=True)[: self.cfg.relocalize_candidates - 1]:
            c = pts[lab == k]
            xy = c[:, :2].mean(0)
            z_top = float(np.percentile(c[:, 2], 98)) - top
            places.append(np.array([*xy, z_top]))
            if abs(z_top - on_table) > 0.01:  # part of it unseen: also resting on the table
                places.append(np.array([*xy, on_table]))
        return places

    def relocalize(self, obs: Observation, names: list[str] | None = None) -> dict[str, bool]:
        """Global search for the named (default: lost) objects; True where found.

        A hypothesis is accepted when its refined confidence reaches ``accept_relocalized``
        and ``accept_of_reference`` of the object's reference; for an object not lost, its
        current pose (refined the same way) competes too, and a search result must beat it
        by ``relocalize_margin``: a search never trades a right pose for a look-alike.
        """
        c = self.cfg
        result = {}
        targets = [
            g
            for g, tr in enumerate(self.tracks)
            if (names is None and tr.state == LOST) or (names is not None and tr.name in names)
        ]
        for g in targets:
            tr = self.tracks[g]
            R0 = self.T0[g][:3, :3]
            hyps = []
            for xyz in self._candidates(obs, g):
                for k in range(c.relocalize_yaws):
                    yaw = 2 * math.pi * k / c.relocalize_yaws
                    T = np.eye(4)
                    T[:3, :3] = rot_z(yaw) @ rot_z(-yaw_of(self.T0[g])) @ R0
                    T[:3, 3] = xyz
                    hyps.append(self._best_shift(obs, g, T))
            others = [h for h, t in enumerate(self.tracks) if h != g and t.state != LOST]
            free = tr.name in self._hinted  # held: may be anywhere the arm is
            hyps = [
                hyp
                for hyp in hyps
                if not self.refutations.refutes(tr.name, hyp[1], obs.t)
                and (free or self._supported(g, hyp[1]))
            ]
            hyps.sort(key=lambda h: -h[0])
            best: dict[str, Any] = {
                "conf": -1.0,
                "rank": -math.inf,
                "T": None,
                "ev": None,
                "displaced": [],
            }

            for T in self._distinct(hyps, c.relocalize_refine):
                self._consider(obs, g, T, others, free, best)
            if best["T"] is not None:
                # the best hypothesis turned half round: an iron lifted and turned by a
                # person was found 180 degrees off at 0.66 (its shape nearly fills the
                # same depth either way) and grasped, placed and regrasped that way; the
                # cheap score had not put its true yaw among the refined
                half = turn_about(best["T"][:3, 3], rot_z(math.pi))
                self._consider(obs, g, half @ best["T"], others, free, best)
            best_conf, best_T, best_ev = best["conf"], best["T"], best["ev"]
            accept = max(c.accept_relocalized, c.accept_of_reference * tr.reference)
            found = best_T is not None and best_conf >= accept
            if found and tr.state != LOST:
                poses = [t.T_world_obj for t in self.tracks]
                held, _ = self.fit.optimise(obs, poses, [g], c.relocalize_iterations)
                held_ev = self.fit.assess(obs, held)[g]
                if held_ev["confidence"] + c.relocalize_margin >= best_conf and not self._unlike(
                    tr, held_ev, obs
                ):
                    best_T, best_conf, best_ev = held[g], held_ev["confidence"], held_ev
                    found = best_conf >= accept
            if found:
                for h in best["displaced"]:  # its estimate was on this object's points
                    other = self.tracks[h]
                    other.state, other.low_frames, other.steady = LOST, 0, 0
                    other.losses += 1
                was_lost = tr.state == LOST
                tr.T_world_obj = tr.T_prev = best_T
                tr.state, tr.low_frames, tr.steady = TRACKING, 0, 0
                tr.confidence, tr.evidence, tr.t = best_conf, best_ev, obs.t
                if was_lost:
                    tr.recoveries += 1
            result[tr.name] = found
        return result

    def refine(self, obs: Observation, names: list[str]) -> dict[str, bool]:
        """Refine the named objects' current poses in ``obs`` (no search elsewhere): a
        close look from another camera before acting. True where the refined pose is
        confident enough to be taken (the search's acceptance rule); it then replaces
        the estimate."""
        c = self.cfg
        gs = [g for g, tr in enumerate(self.tracks) if tr.name in names]
        poses = [t.T_world_obj for t in self.tracks]
        standing = self._standing(gs, poses) if c.refine_standing else ()
        start = [self.shapes.levelled(g, P) if g in standing else P for g, P in enumerate(poses)]
        refined, _ = self.fit.optimise(obs, start, gs, c.relocalize_iterations, standing)
        evidence = self.fit.assess(obs, refined)
        if c.refine_half_turn:
            for g in gs:
                self._half_turn_check(obs, g, poses, refined, evidence, g in standing)
        out = {}
        for g in gs:
            tr, ev = self.tracks[g], evidence[g]
            accept = max(c.accept_relocalized, c.accept_of_reference * tr.reference)
            ok = ev["visible"] >= c.min_visible and ev["confidence"] >= accept
            out[tr.name] = ok = ok and not self._unlike(tr, ev, obs)
            if ok:
                tr.T_world_obj = tr.T_prev = refined[g]
                tr.confidence, tr.evidence, tr.t = ev["confidence"], ev, obs.t
                if tr.state == LOST:
                    tr.recoveries += 1
                tr.state, tr.low_frames = TRACKING, 0
        return out

    def _standing(self, gs: list[int], poses: list[np.ndarray]) -> tuple[int, ...]:
        """Of objects ``gs``, those a close look refines standing: not held, and tilted
        less than ``upright_snap_deg`` from their scanned stance, as tracking at rest
        stands them (:meth:`_settled`). Refined freely from the wrist camera 42 cm above,
        a trained shoe came out 4-11 degrees tilted, from the truth too (replayed looks
        of runs s35 and s31b; its yaw within 1-4): seen from above, a tilt changes the
        picture little, and the grasp at its heel moved with it."""
        cos = math.cos(math.radians(self.cfg.upright_snap_deg))
        return tuple(
            g
            for g in gs
            if self.tracks[g].name not in self._hinted and self.shapes.up_cos(g, poses[g]) >= cos
        )

    def _half_turn_check(
        self,
        obs: Observation,
        g: int,
        poses: list[np.ndarray],
        refined: list[np.ndarray],
        evidence: list[dict[str, float]],
        refined_standing: bool = False,
    ) -> None:
        """A close look also tries the object turned half round about its centre and
        takes it where clearly more confident (``half_turn_margin``) and at least as
        alike in appearance (its feature gain no more than ``half_turn_feature_slack``
        under the estimate's). Updates ``refined[g]`` and ``evidence[g]`` in place.

        From the static camera a near-symmetric object half turned fits about as well
        as the truth: in the missions the iron and the jigsaw were tracked half turned
        27-38% of the time (runs i23, j21), the shoe 18-24% (s30, s31b), and a grasp
        planned on a half-turned shoe closes on air or holds it 8 cm from where it is
        believed. Replayed close looks (the wrist camera 42 cm over the estimate, the
        world at the recorded truth; 26 shoe, 20 iron and 8 jigsaw looks of runs s30,
        s31b, i24, j22):

        * the turned candidate is refined ``half_turn_iterations`` (40), twice the
          estimate's: it starts off by the shape's asymmetry (a shoe turned about its
          centre lies 1-6 cm off the truth). With 20, 2 of the 6 half-turned shoes were
          found; with 40, all 6. It starts at the cheap score's best xy shift
          (``half_turn_shift``, :meth:`_best_shift`): a shoe tracked half turned 7.8 cm
          off (run s38b) turned about its estimate's centre needed 80 iterations to
          reach the truth and lost at 40 (0.41 against 0.50); shifted first, 40 gave
          0.3 cm / 4 deg at 0.69;
        * the iron or jigsaw half turned 2 cm off scores above the right estimate from
          some views (4 of 16 right iron estimates would flip). Its texture then fits a
          little worse (feature gain 0.02-0.07 lower) where a true half turn's fits as
          well or better, hence the appearance rule. Over every look of three runs
          (``bench/close_look.py``, a fresh tracker each), with the standing refinement
          and the shifted start: of run i24's 4 half-turned irons all found and none of
          its 16 right ones turned (without them 2 found, 2 turned); of the shoe's 4
          (s31b, s38b) 3 found, none of 14 right ones turned;
        * a turn about up keeps the height: a candidate that sank or rose more than
          ``half_turn_max_dz`` is not the object (a shoe in its rack, refined half
          turned, sank 3.3 cm into the rack's floor and won; run s33);
        * an estimate tilted out of its scanned stance (``upright_deg``) is stood up
          (levelled about its centre), and its half turn too, both refined turning about
          up alone; the better of the two by the rules above is taken where at least as
          confident as the tilted estimate. The human sets things down standing, and a
          half-turned iron was tracked tilted 22-27 degrees on the table: the check was
          skipped, the grasp tilted it 24 degrees in the fingers and both places on the
          shelf touched down early (tier 2 run i25t2). Replayed, the standing half turn
          (the truth) scored 0.69 against 0.59 tilted; refined freely, it tilted again.

        An object held (hinted) is left alone."""
        tr = self.tracks[g]
        if tr.name in self._hinted:
            return
        c = self.cfg

        def refined_from(T: np.ndarray, standing: bool) -> tuple[np.ndarray, dict[str, float]]:
            trial = list(refined)
            trial[g] = T
            out, _ = self.fit.optimise(
                obs, trial, [g], c.half_turn_iterations, (g,) if standing else ()
            )
            return out[g], self.fit.assess(obs, out)[g]

        if refined_standing:  # refined standing already: its half turn stands too
            start, standing = self.shapes.levelled(g, poses[g]), True
            base = refined[g], evidence[g]
        elif self._upright(g, poses[g]):
            start, standing = poses[g], False
            base = refined[g], evidence[g]
        elif not c.half_turn_level_tilted:
            return
        else:  # the estimate stood up, and its half turn, both kept standing
            start, standing = self.shapes.levelled(g, poses[g]), True
            base = refined_from(start, standing)
        half = turn_about(self.shapes.centre(g, start), rot_z(math.pi)) @ start
        if c.half_turn_shift:
            half = self._best_shift(obs, g, half)[1]
        T, ev = refined_from(half, standing)
        if (
            ev["confidence"] > base[1]["confidence"] + c.half_turn_margin
            and ev["features"] >= base[1]["features"] - c.half_turn_feature_slack
            and abs(T[2, 3] - base[0][2, 3]) <= c.half_turn_max_dz
        ):
            choice, turned = (T, ev), True
        else:
            choice, turned = base, False
        if (turned or standing) and choice[1]["confidence"] >= evidence[g]["confidence"]:
            refined[g], evidence[g] = choice
            self.half_turns_found += turned
            self.levelled_found += standing and not self._upright(g, poses[g])

    def _best_shift(self, obs: Observation, g: int, T: np.ndarray) -> tuple[float, np.ndarray]:
        """The cheap score's best xy shift of hypothesis T (``relocalize_shift``): the
        score counts projected Gaussians landing on the observed surface, and a few
        centimetres off, the right yaw scores below wrong ones that happen to overlap."""
        c = self.cfg
        n = round(c.relocalize_shift / c.relocalize_shift_step)
        steps = np.arange(-n, n + 1) * c.relocalize_shift_step
        best = (-math.inf, T)
        for dx in steps:
            for dy in steps:
                moved = T.copy()
                moved[0, 3] += dx
                moved[1, 3] += dy
                score = self.fit.score(obs, g, moved)
                if score > best[0]:
                    best = (score, moved)
        return best

    @staticmethod
    def _distinct(
        hyps: list[tuple[float, np.ndarray]],
        n: int,
        radius: float = 0.03,
        yaw_deg: float = 20.0,
    ) -> list[np.ndarray]:
        """The ``n`` best-scoring hypotheses (sorted best first) that differ from each
        other by ``radius`` in place or ``yaw_deg`` in yaw: shifted to their best, many
        hypotheses land on the same pose, and refining it twice wastes the search."""
        chosen: list[np.ndarray] = []
        for _, T in hyps:
            same = any(
                np.linalg.norm(T[:2, 3] - C[:2, 3]) < radius
                and abs(math.remainder(yaw_of(T) - yaw_of(C), 2 * math.pi)) < math.radians(yaw_deg)
                for C in chosen
            )
            if not same:
                chosen.append(T)
            if len(chosen) >= n:
                break
        return chosen

    def _consider(
        self,
        obs: Observation,
        g: int,
        T: np.ndarray,
        others: list[int],
        free: bool,
        best: dict[str, Any],
    ) -> None:
        """One relocalisation hypothesis, refined: it becomes ``best`` (updated in place)
        if it passes every check and ranks higher (confidence less a cost for distance
        from the last estimate; a tie goes to the better features)."""
        c, tr = self.cfg, self.tracks[g]
        poses = [t.T_world_obj for t in self.tracks]
        poses[g] = T
        # another estimate where this hypothesis is: judged as if it were not there,
        # and the hypothesis wins the place only if clearly more confident (seen:
        # the jigsaw's estimate had slid onto the iron's points and, at 0.45
        # confidence, kept the lost iron from ever being found there)
        blocking = [h for h in others if self.relations.overlap(g, T, h, poses[h])]
        if any(self.tracks[h].name in self._hinted for h in blocking):
            return  # never where the gripper holds something
        view = [self._out_of_view(P) if h in blocking else P for h, P in enumerate(poses)]
        refined, _ = self.fit.optimise(obs, view, [g], c.relocalize_iterations)
        if self.refutations.refutes(tr.name, refined[g], obs.t):
            return  # the refinement slid back to where a grasp found nothing
        if not (free or self._supported(g, refined[g])):
            return  # floating: not where an object at rest can be
        # refined onto another tracked object's estimate: the same contest as blocking
        clash = [
            h for h in others if h not in blocking and self._contested(g, refined[g], h, poses[h])
        ]
        contenders = blocking + clash
        ev = self.fit.assess(
            obs, [self._out_of_view(P) if h in clash else P for h, P in enumerate(refined)]
        )[g]
        if self._unlike(tr, ev, obs):
            return  # its appearance says it is something else (see _unlike)
        if contenders:
            # each contender judged in this frame without this object: its track's
            # confidence comes from the tracking camera, and an estimate that had slid
            # onto the iron's place (0.77 there) explained a wrist view of it at 0.33-0.48
            # while the iron's model scored 0.80 (it used to be refused outright)
            incumbent = max(
                (self._defend(obs, g, h, refined[g], best) for h in contenders),
                key=lambda e: e["confidence"],
            )
            if ev["confidence"] < incumbent["confidence"] + self._contest_margin(ev, incumbent):
                return
        away = float(np.linalg.norm(refined[g][:2, 3] - tr.T_world_obj[:2, 3]))
        rank = ev["confidence"] - c.relocalize_distance_cost * away
        better = rank > best["rank"] + c.relocalize_tie
        tie = abs(rank - best["rank"]) <= c.relocalize_tie
        if better or (tie and best["ev"] is not None and ev["features"] > best["ev"]["features"]):
            best.update(conf=ev["confidence"], rank=rank, T=refined[g], ev=ev)
            # clash is contested by construction; blocking was judged before the refinement
            best["displaced"] = clash + [
                h for h in blocking if self._contested(g, refined[g], h, poses[h])
            ]

    def _contest_margin(self, challenger: dict[str, float], incumbent: dict[str, float]) -> float:
        """How much more confident a search hypothesis must be than the estimate it would
        displace: ``relocalize_margin``, less ``contest_feature_weight`` times how much
        better the hypothesis explains the pixels' features (never below zero: it must
        still be the more confident).

        Depth and silhouette alone barely tell look-alikes apart (a jigsaw's model fits
        an iron's points at 0.70-0.78); appearance does better. Seen (iron run i10): the
        iron on its own points refined to 0.78 (features 0.29), the jigsaw's estimate
        there at its best 0.70 (features 0.13): short of the full margin, so the iron
        was never found again under the jigsaw's estimate."""
        gain = max(0.0, challenger["features"] - incumbent["features"])
        return max(0.0, self.cfg.relocalize_margin - self.cfg.contest_feature_weight * gain)

    def _defend(
        self, obs: Observation, g: int, h: int, at: np.ndarray, best: dict[str, Any]
    ) -> dict[str, float]:
        """How well object h explains this frame, with g out of view, at its best: its
        estimate as it is and refined, and the ``defend_refine`` best-scoring of its
        turns (``relocalize_yaws``) about its own centre and about the contested place
        (g's centre at pose ``at``), refined; the evidence (:meth:`PoseFitter.assess`) of the most
        confident.

        A contest must be won against the object at its best, not against its estimate
        of the moment. Seen (iron run i4): a person had turned the iron 90 degrees and
        its estimate followed the place but not the turn (131 degrees off, 0.54); the
        jigsaw's search refined a jigsaw onto the iron's points at 0.73 and displaced
        it; the lost iron was then found on the jigsaw, and grasped there. In run i7 the
        iron's estimate was 7 cm and 112 degrees off (0.44): refined from there it
        reached 0.50, the jigsaw on the iron's points 0.73; the iron at the contested
        place 0.85. Kept in ``best`` per contender and place: every hypothesis of one
        search sees the same frame and estimates.
        """
        c = self.cfg
        centre_g = self.shapes.centre(g, at)
        key = (h, *np.round(centre_g[:2] / 0.03).astype(int).tolist())
        defended = best.setdefault("defended", {})
        if key in defended:
            return defended[key]
        poses = [
            self._out_of_view(t.T_world_obj) if k == g else t.T_world_obj
            for k, t in enumerate(self.tracks)
        ]
        T_h = poses[h]
        centre_h = self.shapes.centre(h, T_h)
        moved = T_h.copy()
        moved[:2, 3] += centre_g[:2] - centre_h[:2]
        turns = []
        for base, pivot in (
            (T_h, centre_h),
            (moved, self.shapes.centre(h, moved)),
        ):
            for k in range(c.relocalize_yaws):
                T = turn_about(pivot, rot_z(2 * math.pi * k / c.relocalize_yaws)) @ base
                turns.append((self.fit.score(obs, h, T), T))
        turns.sort(key=lambda s: -s[0])
        top = self.fit.assess(obs, poses)[h]
        for T in [T_h] + [T for _, T in turns[: c.defend_refine]]:
            trial = list(poses)
            trial[h] = T
            refined, _ = self.fit.optimise(obs, trial, [h], c.relocalize_iterations)
            ev = self.fit.assess(obs, refined)[h]
            if ev["confidence"] > top["confidence"]:
                top = ev
        defended[key] = top
        return top

    @staticmethod
    def _out_of_view(T: np.ndarray) -> np.ndarray:
        """T moved 100 m down: rendered nowhere, so it neither occludes nor claims pixels."""
        far = T.copy()
        far[2, 3] -= 100.0
        return far

    def _supported(self, g: int, T: np.ndarray) -> bool:
        """Could object g rest at pose T: on the table or on a tracked object
        (:meth:`ObjectRelations.supported`)?"""
        others = [(h, t.T_world_obj) for h, t in enumerate(self.tracks) if t.state != LOST]
        return self.relations.supported(g, T, others)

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
            self._hold_still(poses, ev, held, list(range(self.G)), scan)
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

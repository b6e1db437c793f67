"""The global search for an object the tracker lost (or was asked to find): where it
may be, which pose there to believe, and whose estimate that displaces.

Candidate positions come from depth points above the table, inside the scanned
workspace, that no confident estimate explains (:meth:`ObjectSearch.claims`); at each,
a full circle of yaw hypotheses is scored cheaply (:meth:`PoseFitter.score` at its best
xy shift), and the best few distinct ones are refined with the tracker's optimiser and
judged: not where touch refuted the object, not floating, not where its appearance says
it is something else, and where another estimate stands only if clearly more confident
than that object at its best (:meth:`ObjectSearch.defend`). The published POGS code
raises an error when an object leaves its window instead.

Its inputs are explicit (:class:`ObjectSearch`'s arguments): the tracks it reads and
updates, the scan poses, the fitter that renders and refines, the objects' shapes, how
they stand to each other, what touch refuted, the settings, what is held and the
appearance test. The :class:`~pogs_bt.perception.tracking.tracker.Tracker` owns them
all and passes its own. torch + numpy (+ scikit-learn's DBSCAN) only.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection
from typing import TYPE_CHECKING, Any

import numpy as np
import torch

from pogs_bt.geometry import rot_z, turn_about, yaw_of
from pogs_bt.perception.tracking.observation import Observation
from pogs_bt.perception.tracking.track import LOST, TRACKING, ObjectTrack

if TYPE_CHECKING:
    from pogs_bt.perception.tracking.config import TrackerConfig
    from pogs_bt.perception.tracking.object_shapes import ObjectShapes
    from pogs_bt.perception.tracking.pose_fit import PoseFitter
    from pogs_bt.perception.tracking.refutations import Refutations
    from pogs_bt.perception.tracking.relations import ObjectRelations

#: does this evidence (:meth:`PoseFitter.assess`) in this frame say the track's pose is
#: another object (:meth:`Tracker.unlike`)?
Unlike = Callable[[ObjectTrack, dict[str, float], Observation], bool]


class ObjectSearch:
    """Finds objects anywhere in the workspace, at any yaw.

    ``tracks``: the estimates, read and updated in place (the caller's own list, one per
    object, indexed like the fitter's objects); ``T0``: the objects' scan poses
    (``T_world_obj``); ``fit``: renders, scores, refines and assesses poses; ``shapes``,
    ``relations``, ``refutations``: the objects' shapes, how two stand, what touch
    refuted; ``config``: the search's settings (``relocalize_*``, ``accept_*``,
    ``claim_of_reference``, ``contest_feature_weight``, ``defend_refine``, ``seed``);
    ``table_z``: the table's height (world, m); ``workspace``: the (lo, hi) xy corners
    (world, m) a search looks in; ``held``: the names of the objects held now (searched
    anywhere the arm is; never displaced); ``unlike``: the appearance test."""

    def __init__(
        self,
        tracks: list[ObjectTrack],
        T0: list[np.ndarray],
        fit: PoseFitter,
        shapes: ObjectShapes,
        relations: ObjectRelations,
        refutations: Refutations,
        config: TrackerConfig,
        table_z: float,
        workspace: tuple[np.ndarray, np.ndarray],
        held: Callable[[], Collection[str]],
        unlike: Unlike,
    ):
        self.tracks, self.T0 = tracks, T0
        self.fit, self.shapes = fit, shapes
        self.relations, self.refutations = relations, refutations
        self.cfg, self.table_z, self.workspace = config, table_z, workspace
        self.held, self.unlike = held, unlike

    def claims(self, tr: ObjectTrack) -> bool:
        """Does this estimate explain its pixels well enough to keep other objects'
        searches off them? Tracking, at ``claim_of_reference`` of its reference or more.

        An estimate left where its object stood, on another object put there since,
        explains that object's points weakly (at some 0.7 of its reference) but still as
        `tracking`; if it claimed them, the other object's search would never try its
        true place. Unclaimed, a weak estimate far off its own object leaves that
        object's points to a look-alike's search, which takes them without a contest where
        it does not overlap the estimate: so a hypothesis near a weak estimate (footprints
        touching, :meth:`ObjectRelations.near`) contests it too (bench/RESULTS.md,
        2026-12-15, fourth session)."""
        return tr.state == TRACKING and tr.confidence >= self.cfg.claim_of_reference * tr.reference

    def contested(self, g: int, T_g: np.ndarray, h: int, T_h: np.ndarray) -> bool:
        """Does g at T_g dispute h's estimate T_h: one place, or near a weak estimate."""
        if self.relations.overlap(g, T_g, h, T_h):
            return True
        return not self.claims(self.tracks[h]) and self.relations.near(g, T_g, h, T_h)

    def supported(self, g: int, T: np.ndarray) -> bool:
        """Could object g rest at pose T: on the table or on a tracked object
        (:meth:`ObjectRelations.supported`)?"""
        others = [(h, t.T_world_obj) for h, t in enumerate(self.tracks) if t.state != LOST]
        return self.relations.supported(g, T, others)

    def candidates(self, obs: Observation, g: int) -> list[np.ndarray]:
        """Positions where the object may be: its last estimate, then clusters of points
        above the table that no confident estimate explains (:meth:`claims`), largest
        first (:meth:`_cluster_places`).

        An object refuted lately (:meth:`Refutations.doubted`) is looked for on the claimed points
        too (clusters of all the points, after the free ones: the shelf's and rack's
        would crowd the list; not of the claimed points alone: an estimate that covers
        part of an object splits it in two off-centre clusters): where the free points
        gave a place that touch or a close look then refuted, the object may be under a
        look-alike's estimate: two look-alikes moved one after the other can swap places
        in tracking, each estimate then claiming the other's points, and a search of the
        free points alone finds the refuted place again every time (bench/RESULTS.md,
        2026-12-15, fifth session). A hypothesis on claimed points is contested
        (:meth:`consider`): the claimer is judged at its best."""
        with torch.no_grad():
            r = self.fit.render(obs, [t.T_world_obj for t in self.tracks])
        claimed = torch.zeros_like(obs.above_table)
        for k, tr in enumerate(self.tracks):
            if k != g and self.claims(tr):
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
        lo, hi = self.workspace
        pts = pts[((pts[:, :2] >= lo) & (pts[:, :2] <= hi)).all(1)]
        if len(pts) < 10:
            return []
        rng = np.random.default_rng(self.cfg.seed)
        if len(pts) > 3000:
            pts = pts[rng.choice(len(pts), 3000, replace=False)]
        lab = DBSCAN(eps=0.02, min_samples=8).fit_predict(pts)
        sizes = [(int((lab == k).sum()), k) for k in set(lab.tolist()) - {-1}]
        top = float(self.shapes.top[g])
        on_table = self.table_z - self.shapes.bottom[g]
        places = []
        for _, k in sorted(sizes, reverse=True)[: self.cfg.relocalize_candidates - 1]:
            c = pts[lab == k]
            xy = c[:, :2].mean(0)
            z_top = float(np.percentile(c[:, 2], 98)) - top
            places.append(np.array([*xy, z_top]))
            if abs(z_top - on_table) > 0.01:  # part of it unseen: also resting on the table
                places.append(np.array([*xy, on_table]))
        return places

    def run(self, obs: Observation, names: list[str] | None = None) -> dict[str, bool]:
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
            for xyz in self.candidates(obs, g):
                for k in range(c.relocalize_yaws):
                    yaw = 2 * math.pi * k / c.relocalize_yaws
                    T = np.eye(4)
                    T[:3, :3] = rot_z(yaw) @ rot_z(-yaw_of(self.T0[g])) @ R0
                    T[:3, 3] = xyz
                    hyps.append(self.fit.best_shift(obs, g, T))
            others = [h for h, t in enumerate(self.tracks) if h != g and t.state != LOST]
            free = tr.name in self.held()  # held: may be anywhere the arm is
            hyps = [
                hyp
                for hyp in hyps
                if not self.refutations.refutes(tr.name, hyp[1], obs.t)
                and (free or self.supported(g, hyp[1]))
            ]
            hyps.sort(key=lambda h: -h[0])
            best: dict[str, Any] = {
                "conf": -1.0,
                "rank": -math.inf,
                "T": None,
                "ev": None,
                "displaced": [],
            }

            for T in self.distinct(hyps, c.relocalize_refine):
                self.consider(obs, g, T, others, free, best)
            if best["T"] is not None:
                # the best hypothesis turned half round: an iron lifted and turned by a
                # person was found 180 degrees off at 0.66 (its shape nearly fills the
                # same depth either way) and grasped, placed and regrasped that way; the
                # cheap score had not put its true yaw among the refined
                half = turn_about(best["T"][:3, 3], rot_z(math.pi))
                self.consider(obs, g, half @ best["T"], others, free, best)
            best_conf, best_T, best_ev = best["conf"], best["T"], best["ev"]
            accept = max(c.accept_relocalized, c.accept_of_reference * tr.reference)
            found = best_T is not None and best_conf >= accept
            if found and tr.state != LOST:
                poses = [t.T_world_obj for t in self.tracks]
                held, _ = self.fit.optimise(obs, poses, [g], c.relocalize_iterations)
                held_ev = self.fit.assess(obs, held)[g]
                if held_ev["confidence"] + c.relocalize_margin >= best_conf and not self.unlike(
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

    @staticmethod
    def distinct(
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

    def consider(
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
        if any(self.tracks[h].name in self.held() for h in blocking):
            return  # never where the gripper holds something
        view = [self._out_of_view(P) if h in blocking else P for h, P in enumerate(poses)]
        refined, _ = self.fit.optimise(obs, view, [g], c.relocalize_iterations)
        if self.refutations.refutes(tr.name, refined[g], obs.t):
            return  # the refinement slid back to where a grasp found nothing
        if not (free or self.supported(g, refined[g])):
            return  # floating: not where an object at rest can be
        # refined onto another tracked object's estimate: the same contest as blocking
        clash = [
            h for h in others if h not in blocking and self.contested(g, refined[g], h, poses[h])
        ]
        contenders = blocking + clash
        ev = self.fit.assess(
            obs, [self._out_of_view(P) if h in clash else P for h, P in enumerate(refined)]
        )[g]
        if self.unlike(tr, ev, obs):
            return  # its appearance says it is something else (see Tracker.unlike)
        if contenders:
            # each contender judged in this frame without this object: its track's
            # confidence comes from the tracking camera, and an estimate that had slid
            # onto the iron's place (0.77 there) explained a wrist view of it at 0.33-0.48
            # while the iron's model scored 0.80 (it used to be refused outright)
            incumbent = max(
                (self.defend(obs, g, h, refined[g], best) for h in contenders),
                key=lambda e: e["confidence"],
            )
            if ev["confidence"] < incumbent["confidence"] + self.contest_margin(ev, incumbent):
                return
        away = float(np.linalg.norm(refined[g][:2, 3] - tr.T_world_obj[:2, 3]))
        rank = ev["confidence"] - c.relocalize_distance_cost * away
        better = rank > best["rank"] + c.relocalize_tie
        tie = abs(rank - best["rank"]) <= c.relocalize_tie
        if better or (tie and best["ev"] is not None and ev["features"] > best["ev"]["features"]):
            best.update(conf=ev["confidence"], rank=rank, T=refined[g], ev=ev)
            # clash is contested by construction; blocking was judged before the refinement
            best["displaced"] = clash + [
                h for h in blocking if self.contested(g, refined[g], h, poses[h])
            ]

    def contest_margin(self, challenger: dict[str, float], incumbent: dict[str, float]) -> float:
        """How much more confident a search hypothesis must be than the estimate it would
        displace: ``relocalize_margin``, less ``contest_feature_weight`` times how much
        better the hypothesis explains the pixels' features (never below zero: it must
        still be the more confident).

        Depth and silhouette alone barely tell look-alikes apart (a jigsaw's model fits
        an iron's points at 0.70-0.78); appearance does better. With the full margin an
        object refined on its own points, ahead of a look-alike's estimate there but by
        less than the margin and with much the better features, is never found again
        under that estimate (bench/RESULTS.md, 2026-12-15, fifth session)."""
        gain = max(0.0, challenger["features"] - incumbent["features"])
        return max(0.0, self.cfg.relocalize_margin - self.cfg.contest_feature_weight * gain)

    def defend(
        self, obs: Observation, g: int, h: int, at: np.ndarray, best: dict[str, Any]
    ) -> dict[str, float]:
        """How well object h explains this frame, with g out of view, at its best: its
        estimate as it is and refined, and the ``defend_refine`` best-scoring of its
        turns (``relocalize_yaws``) about its own centre and about the contested place
        (g's centre at pose ``at``), refined; the evidence (:meth:`PoseFitter.assess`) of the most
        confident.

        A contest must be won against the object at its best, not against its estimate
        of the moment: an estimate that followed its object's move but not its turn
        scores low, a look-alike refined onto the object's points beats it, and the two
        swap identities (a grasp then holds the wrong object); an estimate centimetres
        off, refined from where it is, may still lose where the object turned about the
        contested place wins (bench/RESULTS.md, 2026-12-15, fourth session). Kept in
        ``best`` per contender and place: every hypothesis of one search sees the same
        frame and estimates.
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

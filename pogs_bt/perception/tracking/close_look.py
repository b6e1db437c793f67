"""The close look: an object's estimate refined in a frame from another camera (the
wrist camera over it, before a grasp or a place), stood up where it was tracked tilted
at rest, and tried half turned.

From the tracking camera a near-symmetric object half turned explains the frame about
as well as the truth (:meth:`CloseLook.half_turn_check` has the measurements); a view
from above, close, mostly tells them apart. Its inputs are explicit
(:class:`CloseLook`'s arguments): the tracks it updates, the fitter, the shapes, the
settings, what is held, the appearance and upright tests; the
:class:`~pogs_bt.perception.tracking.tracker.Tracker` passes its own. torch + numpy only.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Collection
from typing import TYPE_CHECKING

import numpy as np

from pogs_bt.geometry import rot_z, turn_about
from pogs_bt.perception.tracking.observation import Observation
from pogs_bt.perception.tracking.track import LOST, TRACKING, ObjectTrack

if TYPE_CHECKING:
    from pogs_bt.perception.tracking.config import TrackerConfig
    from pogs_bt.perception.tracking.object_shapes import ObjectShapes
    from pogs_bt.perception.tracking.pose_fit import PoseFitter
    from pogs_bt.perception.tracking.search import Unlike


class CloseLook:
    """Refines named objects in a close view.

    ``tracks``: the estimates, updated in place where a look is taken (the caller's own
    list, indexed like the fitter's objects); ``fit``: refines and assesses poses;
    ``shapes``: the objects' shapes (centre, up axis, levelled pose); ``config``: the
    look's settings (``refine_*``, ``half_turn_*``, ``upright_snap_deg``, ``accept_*``,
    ``min_visible``, ``relocalize_iterations``); ``held``: the names of the objects held
    now (left as they are); ``unlike``: the appearance test (:meth:`Tracker.unlike`);
    ``upright``: does object g at pose T stand as scanned (:meth:`Tracker.upright`)?"""

    def __init__(
        self,
        tracks: list[ObjectTrack],
        fit: PoseFitter,
        shapes: ObjectShapes,
        config: TrackerConfig,
        held: Callable[[], Collection[str]],
        unlike: Unlike,
        upright: Callable[[int, np.ndarray], bool],
    ):
        self.tracks, self.fit, self.shapes, self.cfg = tracks, fit, shapes, config
        self.held, self.unlike, self.upright = held, unlike, upright
        self.half_turns_found = 0  # close looks that found an object half turned
        self.levelled_found = 0  # close looks that stood a tilted estimate up

    def run(self, obs: Observation, names: list[str]) -> dict[str, bool]:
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
                self.half_turn_check(obs, g, poses, refined, evidence, g in standing)
        out = {}
        for g in gs:
            tr, ev = self.tracks[g], evidence[g]
            accept = max(c.accept_relocalized, c.accept_of_reference * tr.reference)
            ok = ev["visible"] >= c.min_visible and ev["confidence"] >= accept
            out[tr.name] = ok = ok and not self.unlike(tr, ev, obs)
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
        stands them (:meth:`Tracker.settled`). Refined freely from the wrist camera 42 cm above,
        a trained shoe came out 4-11 degrees tilted, from the truth too, its yaw within 1-4
        degrees: seen from above, a tilt changes the picture little, and a grasp planned at
        its heel moves with it (bench/RESULTS.md, 2026-12-18, tenth session)."""
        cos = math.cos(math.radians(self.cfg.upright_snap_deg))
        return tuple(
            g
            for g in gs
            if self.tracks[g].name not in self.held() and self.shapes.up_cos(g, poses[g]) >= cos
        )

    def half_turn_check(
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
        as the truth: the iron, the jigsaw and the shoe are tracked half turned for a
        fifth to a third of a mission's frames, and a grasp planned on a half-turned shoe
        closes on air or holds it centimetres from where it is believed. The check runs
        on the wrist camera's view 42 cm over the estimate, under these rules (measured
        on replayed looks, ``bench/close_look.py``; bench/RESULTS.md, 2026-12-18, ninth
        and tenth sessions):

        * the turned candidate is refined ``half_turn_iterations`` (40), twice the
          estimate's: it starts off by the shape's asymmetry (a shoe turned about its
          centre lies 1-6 cm off the truth), and at 20 most half-turned shoes stayed
          unfound. It starts at the cheap score's best xy shift (``half_turn_shift``,
          :meth:`PoseFitter.best_shift`): turned about the centre of an estimate several
          centimetres off, it can need twice the iterations to reach the truth;
        * the iron or jigsaw half turned 2 cm off scores above the right estimate from
          some views. Its texture then fits a little worse (feature gain 0.02-0.07 lower)
          where a true half turn's fits as well or better, hence the appearance rule;
        * a turn about up keeps the height: a candidate that sank or rose more than
          ``half_turn_max_dz`` is not the object (a shoe in its rack, refined half
          turned, can sink into the rack's floor and win);
        * an estimate tilted out of its scanned stance (``upright_deg``) is stood up
          (levelled about its centre), and its half turn too, both refined turning about
          up alone; the better of the two by the rules above is taken where at least as
          confident as the tilted estimate. The human sets things down standing, but an
          estimate can be tilted and half turned at once, and a grasp planned on it tilts
          the object in the fingers so that the place touches down early; refined freely,
          the standing truth tilts again.

        An object held (hinted) is left alone."""
        tr = self.tracks[g]
        if tr.name in self.held():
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
        elif self.upright(g, poses[g]):
            start, standing = poses[g], False
            base = refined[g], evidence[g]
        elif not c.half_turn_level_tilted:
            return
        else:  # the estimate stood up, and its half turn, both kept standing
            start, standing = self.shapes.levelled(g, poses[g]), True
            base = refined_from(start, standing)
        half = turn_about(self.shapes.centre(g, start), rot_z(math.pi)) @ start
        if c.half_turn_shift:
            half = self.fit.best_shift(obs, g, half)[1]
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
            self.levelled_found += standing and not self.upright(g, poses[g])

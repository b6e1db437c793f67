"""How often the grasps ``grasp`` plans hold, in the simulator, as the pose they are
planned on is off by a known error.

The shoe runs close the fingers on air often (held on the 3rd or 4th candidate, and
four misses end a grasp) although the wrist look leaves the shoe 0.3-1 cm off. This
takes the object at its true place in a scene, plans the grasps (``grasp_candidates``,
what ``grasp`` tries, best first) on the trained model's Gaussians at the truth moved by
an error (a horizontal shift of the given size in a random direction and a turn about
the object's centre of the given size, either way), and asks the simulator's grasp
contact (pad rays and the friction cone, :func:`pogs_bt.sim.physics.grasp_contact`)
whether each candidate, executed where planned, would hold the true object::

    python bench/grasp_hold.py SCENE MODEL OBJECT [--errors 0,0.01,0.02] [--turns 0,5]

e.g. ``python bench/grasp_hold.py shoe_rack runs/s30/model shoe``; ``--run RUN --at T,..``
takes the layouts a mission's truth had at those times instead (the shoe in its rack,
where the regrasps start). Reachability is left
out (``grasp`` skips unreachable candidates). Printed per error: the first candidate's
hold rate, how often one of the first four holds (``max_empty_closes``), and per sampler
(``source``) the hold rate of its candidates among the first six.
"""

from __future__ import annotations

import argparse
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from pogs_bt.behaviors.grasp import Grasp
from pogs_bt.behaviors.objects import model_points
from pogs_bt.clock import SimClock
from pogs_bt.geometry import exp_so3, rot_z, turn_about
from pogs_bt.manipulation.grasping import grasp_candidates
from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.gripper import ROBOTIQ_STROKES
from pogs_bt.perception.scene_model import SceneModel
from pogs_bt.sim import physics
from pogs_bt.sim.truth import sim_truth_fn
from pogs_bt.sim.world import SimSettings, SimWorld


def perturbed(T: np.ndarray, centre: np.ndarray, shift: float, turn_deg: float, rng) -> np.ndarray:
    """T shifted ``shift`` m horizontally in a random direction and turned ``turn_deg``
    (either way) about world up through ``centre``."""
    a = rng.uniform(0, 2 * math.pi)
    sign = rng.choice([-1.0, 1.0])
    out = turn_about(centre, rot_z(sign * math.radians(turn_deg))) @ T
    out[:2, 3] += shift * np.array([math.cos(a), math.sin(a)])
    return out


def tilted(T: np.ndarray, centre: np.ndarray, tilt_deg: float, rng) -> np.ndarray:
    """T tilted ``tilt_deg`` about a random level axis through ``centre``."""
    if tilt_deg == 0:
        return T.copy()
    a = rng.uniform(0, 2 * math.pi)
    axis = np.array([math.cos(a), math.sin(a), 0.0])
    return turn_about(centre, exp_so3(axis * math.radians(tilt_deg))) @ T


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("scene")
    ap.add_argument("model", type=Path)
    ap.add_argument("object")
    ap.add_argument("--errors", default="0,0.01,0.02", help="shifts, m")
    ap.add_argument("--turns", default="0,5", help="turns, deg")
    ap.add_argument("--trials", type=int, default=12, help="random errors per setting")
    ap.add_argument(
        "--tilt",
        type=float,
        default=0.0,
        help="plan on the estimate tilted this much (deg, about a random level axis "
        "through its centre) and move the grasps by the correction that stands it up: "
        "how the grasp's look corrects grasps planned before it",
    )
    ap.add_argument(
        "--run",
        type=Path,
        help="a mission's output folder: take the layouts its truth had at --at times "
        "(e.g. the shoe in its rack, where regrasps start) instead of the scene's own",
    )
    ap.add_argument("--at", default="", help="times in --run, s, comma separated")
    ap.add_argument(
        "--param",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="a grasp parameter other than its default, e.g. rank_by=score",
    )
    a = ap.parse_args()
    model = SceneModel.load(a.model)
    if a.run is None:
        world = SimWorld(RobotSettings(), SimClock(), SimSettings(scene=a.scene), seed=0)
        layouts = [("the scene's layout", world)]
    else:
        from replay import records_at, world_at

        layouts = [
            (f"{a.run.name} at {t:g} s", world_at(model, a.scene, records_at(a.run, t)))
            for t in (float(x) for x in a.at.split(",") if x)
        ]
    for where, world in layouts:
        hold_rates(world, model, a, where)


def hold_rates(world: SimWorld, model: SceneModel, a: argparse.Namespace, where: str) -> None:
    """The table for one layout of the scene."""
    truth = sim_truth_fn(model, world)()
    label = model.meta["sim_truth"][a.object]["label"]
    target = world.object(label)
    movable = [o for o in world.objects if o.movable]
    obj = model.object(a.object)
    import yaml

    overrides = {k: yaml.safe_load(v) for k, v in (x.split("=", 1) for x in a.param)}
    settings = Grasp.Params(object=a.object, **overrides)  # what grasp runs with
    T_true = truth[a.object]
    pts_true, _ = model_points(model, obj, T_true)
    centre = pts_true.mean(0)
    others = [
        model_points(model, o, truth[o.name])[0]
        for o in model.objects
        if o.name in truth and o.name != a.object
    ]
    obstacles = np.concatenate(others) if others else np.zeros((0, 3))
    obstacles = obstacles[np.linalg.norm(obstacles[:, :2] - centre[:2], axis=1) < 0.2]
    print(
        f"{a.scene} {a.object} ({where}): grasps planned on the model at the truth moved "
        "by an error"
        + (f", planned tilted {a.tilt:g} deg and stood up" if a.tilt else "")
        + "".join(f", {x}" for x in a.param)
    )
    print(f"{'shift cm':>8} {'turn':>5} {'1st holds':>10} {'one of 4':>9}  per sampler (first 6)")
    for shift in (float(x) for x in a.errors.split(",")):
        for turn in (float(x) for x in a.turns.split(",")):
            rng = np.random.default_rng(0)
            first, any4, by_source = [], [], defaultdict(list)
            for trial in range(a.trials):
                T_est = perturbed(T_true, centre, shift, turn, rng)
                T_plan = tilted(T_est, pts_true.mean(0), a.tilt, rng)
                pts, nrm = model_points(model, obj, T_plan)
                grasps = grasp_candidates(
                    pts,
                    nrm,
                    obstacles,
                    model.table_z,
                    ROBOTIQ_STROKES["2f85"],
                    settings.candidates,
                    settings.cone_deg,
                    settings.wider_cone_deg,
                    settings.sections,
                    seed=trial,
                    rank_by=settings.rank_by,
                )[: settings.candidates]
                held = []
                D = T_est @ np.linalg.inv(T_plan)  # the look's correction: stood up
                for g in grasps:
                    c = physics.grasp_contact(
                        movable, D @ g.T_world_tcp, ROBOTIQ_STROKES["2f85"], world.settings.friction
                    )
                    held.append(c is not None and c.obj is target)
                    by_source[g.source].append(held[-1])
                first.append(bool(held[:1]) and held[0])
                any4.append(any(held[:4]))
            cells = "  ".join(
                f"{k} {100 * np.mean(v):.0f}% of {len(v)}" for k, v in sorted(by_source.items())
            )
            print(
                f"{100 * shift:8.1f} {turn:5.0f} {100 * np.mean(first):9.0f}% "
                f"{100 * np.mean(any4):8.0f}%  {cells}",
                flush=True,
            )


if __name__ == "__main__":
    main()

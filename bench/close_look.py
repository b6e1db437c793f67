"""The pre-grasp close look replayed for every grasp of a finished run, under several
close-look rules side by side: how often is an object left half turned?

From the static camera a near-symmetric object half turned fits about as well as the
truth, so the grasp's look (the wrist camera over the object, :meth:`Tracker.refine`)
also tries the half turn. For each grasp job of the run the simulator is set to the
truth recorded when the job started, a fresh tracker to the estimates recorded then, the
arm to the look's joints over the estimate; then the look is refined under each rule:

* ``none``: no half-turn check (``refine_half_turn=False``), the estimate refined freely;
* ``ninth``: the ninth session's check (the turned candidate refined 40 iterations from
  where it was turned, taken where 0.03 more confident and alike in appearance, tilted
  estimates stood up first), the estimate refined freely;
* ``standing``: an estimate at rest refined standing (``refine_standing``), the
  turned candidate not shifted;
* ``shifted``: the current ``TrackerConfig``: also the turned candidate shifted to the
  cheap score's best first (``half_turn_shift``; see ``CloseLook.half_turn_check``);
* ``now``: that, and a look whose refined fit is not taken or stays under 0.8 of the
  reference searches the frame too (``grasp``'s look, ``CloseLook``).

Printed per look: the estimate's error before and after each rule; then per rule the
looks left half turned (over 150 degrees from the truth) and the right estimates it
turned wrong::

    python bench/close_look.py RUN MODEL OBJECT [--distance 0.42]

e.g. ``python bench/close_look.py runs/s31b runs/s30/model shoe``. Needs a run with the
simulator's truth in ``tracking.jsonl`` (a simulated run).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from replay import first_records, observe, records_at, scene_of, set_to_records, world_at

from pogs_bt.geometry import pose_error
from pogs_bt.perception.scan_plan import look_down_joints
from pogs_bt.perception.scene_model import SceneModel
from pogs_bt.perception.tracking.tracker import Tracker, TrackerConfig

HALF_TURNED_DEG = 150.0


def rules() -> dict[str, TrackerConfig]:
    now = TrackerConfig()
    ninth = dataclasses.replace(now, refine_standing=False, half_turn_shift=False)
    return {
        "none": dataclasses.replace(ninth, refine_half_turn=False),
        "ninth": ninth,
        "standing": dataclasses.replace(now, half_turn_shift=False),
        "shifted": now,
        "now": now,
    }


# rules whose look, refined and still under LOOK_SEARCH_BELOW of the reference (or not
# taken), also searches the frame (what ``grasp``'s look does, see CloseLook)
SEARCHED_AFTER = {"now"}
LOOK_SEARCH_BELOW = 0.8


def grasp_starts(run: Path) -> list[float]:
    """When each grasp job of the run started (its look follows)."""
    out = []
    with open(run / "events.jsonl") as fh:
        for line in fh:
            e = json.loads(line)
            if e.get("event") == "job_started" and str(e.get("job", "")).startswith("grasp "):
                out.append(float(e["t"]))
    return out


def look(
    model: SceneModel,
    scene: str,
    run: Path,
    name: str,
    t: float,
    configs: dict[str, TrackerConfig],
    dist: float,
) -> tuple[float, float, dict[str, tuple[float, float]]] | None:
    """One replayed look: the error before (cm, deg) and after each rule's refinement of
    the same wrist frame from the same estimates; None where the object has no record
    then or no look is reachable."""
    recs = records_at(run, t)
    if name not in recs:
        return None
    world = world_at(model, scene, recs)
    tracker = Tracker(model, next(iter(configs.values())))
    tracker.start(observe(tracker, world, "static", t))
    first = first_records(run)
    g = [tr.name for tr in tracker.tracks].index(name)
    T_true = np.asarray(recs[name]["T_true"])
    T_rec = np.asarray(recs[name]["T_world_obj"])
    planner = world.robot_settings.planner(world.robot.kin)
    q = look_down_joints(
        world.robot.kin,
        world.robot.q,
        planner.limits,
        planner.finger_half_width,
        tracker.shapes.centre(g, T_rec),
        dist,
    )
    if q is None:
        return None
    world.robot.q = q
    world.clock.advance(0.2)
    obs = observe(tracker, world, "wrist", t)
    after = {}
    for key, cfg in configs.items():  # the rules only differ in what refine reads
        tracker.cfg = cfg
        set_to_records(tracker, recs, first)
        found = tracker.refine(obs, [name])[name]
        tr = tracker.tracks[g]
        if key in SEARCHED_AFTER and (
            not found or tr.confidence < LOOK_SEARCH_BELOW * tr.reference
        ):
            tracker.relocalize(obs, [name])
        e = pose_error(tracker.tracks[g].T_world_obj, T_true)
        after[key] = (100 * e[0], math.degrees(e[1]))
    before = pose_error(T_rec, T_true)
    return 100 * before[0], math.degrees(before[1]), after


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("model", type=Path)
    ap.add_argument("object")
    ap.add_argument("--distance", type=float, default=0.42, help="look distance, m")
    ap.add_argument("--scene", help="default: the run's mission's world.scene")
    a = ap.parse_args()
    model = SceneModel.load(a.model)
    scene = a.scene or scene_of(a.run)
    configs = rules()
    rows, errors = [], []
    print(f"{a.run}: {a.object}, close looks replayed (error from the truth: cm / deg)")
    print(f"{'t, s':>7} {'before':>12}" + "".join(f" {k:>12}" for k in configs))
    for t in grasp_starts(a.run):
        res = look(model, scene, a.run, a.object, t, configs, a.distance)
        if res is None:
            continue
        rows.append((res[1], {k: v[1] for k, v in res[2].items()}))
        errors.append(res[2])
        cells = "".join(f" {v[0]:5.1f} / {v[1]:4.0f}" for v in res[2].values())
        print(f"{t:7.1f} {res[0]:5.1f} / {res[1]:4.0f}{cells}", flush=True)
    if not rows:
        raise SystemExit("no grasp looks to replay")
    half = [r[0] > HALF_TURNED_DEG for r in rows]
    print(f"\n{len(rows)} looks; half turned before the look: {sum(half)}")
    for k in configs:
        left = sum(1 for h, r in zip(half, rows, strict=True) if h and r[1][k] > HALF_TURNED_DEG)
        wrong = sum(
            1 for h, r in zip(half, rows, strict=True) if not h and r[1][k] > HALF_TURNED_DEG
        )
        cm = np.median([e[k][0] for e in errors])
        deg = np.median([e[k][1] for e in errors])
        print(
            f"  {k:>9}: half turned left {left}/{sum(half)}, right ones turned wrong {wrong};"
            f" median error {cm:.1f} cm / {deg:.0f} deg"
        )


if __name__ == "__main__":
    main()

"""Replay one moment of a finished run: a search or a refinement run again, offline.

The simulator is set to the truth recorded in the run's ``tracking.jsonl`` at time T,
the tracker to the estimates recorded then; then the chosen camera's frame is searched
(``relocalize``) or refined (``refine``) for one object, and the result is compared with
the truth. With ``--camera wrist`` the arm first stands at the pre-grasp look (the wrist
camera ``--distance`` above the object's tracked centre, as the grasp's look puts it).

What a failure in a long run was, in a minute: change the tracker, replay the moment.

    python bench/replay.py RUN MODEL OBJECT T [--camera static|wrist] [--mode search|refine]
        [--truth-at T2] [--refuted]

e.g. ``python bench/replay.py runs/s13 runs/s1/model shoe 6.0 --camera wrist``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np

from pogs_bt.clock import SimClock
from pogs_bt.geometry import pose_error, yaw_of
from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.robot_shape import robot_parts
from pogs_bt.perception.scan_plan import look_down_joints
from pogs_bt.perception.scene_model import SceneModel
from pogs_bt.perception.self_filter import robot_pixels
from pogs_bt.perception.tracking.tracker import Tracker, TrackerConfig
from pogs_bt.sim.world import SimSettings, SimWorld


def records_at(run: Path, t: float) -> dict[str, dict]:
    """The last tracking record of every object at or before ``t``."""
    recs: dict[str, dict] = {}
    with open(run / "tracking.jsonl") as fh:
        for line in fh:
            r = json.loads(line)
            if r["t"] <= t + 1e-9:
                recs[r["name"]] = r
    if not recs:
        raise SystemExit(f"{run}/tracking.jsonl has no record at or before t={t}")
    return recs


def first_records(run: Path) -> dict[str, dict]:
    """Each object's first tracking record: its confidence then is the reference the
    run's tracker set at its start (the replay's own start sees another frame)."""
    recs: dict[str, dict] = {}
    with open(run / "tracking.jsonl") as fh:
        for line in fh:
            r = json.loads(line)
            if r["name"] in recs:
                break  # every object records at each step: the first step is complete
            recs[r["name"]] = r
    return recs


def refutations_until(run: Path, t: float) -> list[dict]:
    """The run's ``tracking_refuted`` events at or before ``t``, each with the pose it
    refuted: recorded with the event, or (runs older than that field) the object's
    estimate recorded at that moment."""
    out = []
    with open(run / "events.jsonl") as fh:
        for line in fh:
            e = json.loads(line)
            if e.get("event") == "tracking_refuted" and e["t"] <= t + 1e-9:
                if "T_world_obj" not in e:
                    e["T_world_obj"] = records_at(run, e["t"])[e["object"]]["T_world_obj"]
                out.append(e)
    return out


def scene_of(run: Path) -> str:
    import yaml

    mission = yaml.safe_load((run / "mission.resolved.yaml").read_text())
    scene = str((mission.get("world") or {}).get("scene", "jigsaw_shelf"))
    for key, value in (mission.get("params") or {}).items():  # the world keeps ${param}
        scene = scene.replace("${" + key + "}", str(value))
    return scene


def world_at(model: SceneModel, scene: str, recs: dict[str, dict]) -> SimWorld:
    """A simulator whose objects stand where the run's truth had them."""
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene=scene), 0)
    truth = model.meta.get("sim_truth")
    if not truth:
        raise SystemExit("the model has no sim_truth: it was not trained in the simulator")
    for o in world.objects:
        for name, v in truth.items():
            if v["label"] == o.label and name in recs:
                T_true = np.asarray(recs[name]["T_true"])
                o.T_world_obj = T_true @ np.linalg.inv(np.asarray(v["T_true_obj"]))
    clock.advance(0.1)
    return world


def observe(tracker: Tracker, world: SimWorld, camera: str, t: float):
    cam = world.cameras[camera]
    frame = cam.read()
    K = frame.intrinsics
    parts = robot_parts(world.robot.kin, world.robot.q, world.gripper.width())
    robot = robot_pixels(parts, frame.T_world_camera, K.K, K.width, K.height, frame.depth)
    return tracker.observe(frame, frame.depth, t=t, exclude=robot)


def set_to_records(tracker: Tracker, recs: dict[str, dict], first: dict[str, dict]) -> None:
    """The tracker's estimates, states and confidences as recorded (``recs``), and each
    object's reference confidence as the run's tracker set it at its start (``first``)."""
    for tr in tracker.tracks:
        r = recs[tr.name]
        tr.T_world_obj = tr.T_prev = np.asarray(r["T_world_obj"])
        tr.state, tr.confidence = r["state"], r["confidence"]
        if first[tr.name]["state"] == "tracking":
            tr.reference = first[tr.name]["confidence"]


def describe(tag: str, T: np.ndarray, T_true: np.ndarray, conf: float | None = None) -> str:
    e = pose_error(T, T_true)
    c = "" if conf is None else f"  confidence {conf:.2f}"
    return (
        f"{tag:>8}: {100 * e[0]:5.1f} cm {np.degrees(e[1]):6.1f} deg from the truth"
        f"  (yaw {np.degrees(yaw_of(T)):7.1f}, true {np.degrees(yaw_of(T_true)):7.1f}){c}"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run", type=Path)
    ap.add_argument("model", type=Path)
    ap.add_argument("object")
    ap.add_argument("t", type=float, help="mission time, s")
    ap.add_argument("--camera", choices=["static", "wrist"], default="static")
    ap.add_argument("--mode", choices=["search", "refine", "both"], default="both")
    ap.add_argument("--distance", type=float, default=0.42, help="wrist look distance, m")
    ap.add_argument("--scene", help="default: the run's mission's world.scene")
    ap.add_argument("--width", type=int, default=TrackerConfig.width)
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument(
        "--truth-at",
        type=float,
        help="take the truth from this time instead (default T): the frame a search saw "
        "is the one after the estimates it started from",
    )
    ap.add_argument(
        "--refuted",
        action="store_true",
        help="tell the tracker the run's refutations (grasps on air, looks that did not "
        "see the object) up to T, as the run's tracker had them",
    )
    a = ap.parse_args()

    model = SceneModel.load(a.model)
    recs = records_at(a.run, a.t)
    if a.object not in recs:
        raise SystemExit(f"no object {a.object!r} in the run: {sorted(recs)}")
    if a.truth_at is not None:
        later = records_at(a.run, a.truth_at)
        for name, r in recs.items():
            r["T_true"] = later[name]["T_true"]
    world = world_at(model, a.scene or scene_of(a.run), recs)
    T_true = np.asarray(recs[a.object]["T_true"])
    T_rec = np.asarray(recs[a.object]["T_world_obj"])
    if a.camera == "wrist":
        robot = world.robot
        centre = T_rec[:3, 3]
        q = look_down_joints(
            robot.kin,
            robot.q,
            world.robot_settings.safety,
            world.robot_settings.gripper.stroke / 2,
            centre,
            a.distance,
        )
        if q is None:
            raise SystemExit(f"no safe look at {centre.round(3)} from {a.distance} m")
        robot.q = q

    modes = ["search", "refine"] if a.mode == "both" else [a.mode]
    first = first_records(a.run)
    print(
        f"{a.run} t={a.t}: {a.object} {recs[a.object]['state']} "
        f"(confidence {recs[a.object]['confidence']:.2f}), camera {a.camera}"
    )
    print(describe("recorded", T_rec, T_true))
    for mode in modes:
        tracker = Tracker(model, TrackerConfig(iterations=a.iterations, width=a.width))
        tracker.start(observe(tracker, world, "static", a.t))
        set_to_records(tracker, recs, first)
        if a.refuted:
            for e in refutations_until(a.run, a.t):
                T_ref = np.asarray(e["T_world_obj"])
                window = e.get("window") or (None, None)
                where = T_ref[:3, 3] if e.get("place") else T_ref
                tracker.refute(e["object"], where, e["t"], *window)
        obs = observe(tracker, world, a.camera, a.t)
        g = [tr.name for tr in tracker.tracks].index(a.object)
        poses = [tr.T_world_obj for tr in tracker.tracks]
        poses[g] = T_true
        at_truth = tracker.fit.assess(obs, poses)[g]["confidence"]
        t0 = time.perf_counter()
        run = tracker.relocalize if mode == "search" else tracker.refine
        found = run(obs, [a.object])[a.object]
        tr = tracker.track(a.object)
        took = time.perf_counter() - t0
        print(
            describe(mode, tr.T_world_obj, T_true, tr.confidence)
            + f"  {'taken' if found else 'not taken'}, {took:.1f} s"
            + f"  (confidence at the truth {at_truth:.2f})"
        )
        for other in tracker.tracks:
            if other.name != a.object:
                print(
                    describe(
                        other.name[:8], other.T_world_obj, np.asarray(recs[other.name]["T_true"])
                    )
                    + f"  {other.state}"
                )


if __name__ == "__main__":
    main()

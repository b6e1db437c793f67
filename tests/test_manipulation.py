"""Grasp sampling, and the object-reset mission with injected failures (oracle model)."""

from __future__ import annotations

import itertools
import json
import math
from pathlib import Path

import numpy as np
import pytest

from pogs_bt.mission import load
from pogs_bt.motion.gripper import ROBOTIQ_STROKES
from pogs_bt.perception.grasping.antipodal import (
    GripperGeometry,
    sample_grasps,
    section_grasps,
)
from pogs_bt.runner import execute, prepare
from pogs_bt.sim.truth import sim_truth_fn

ROOT = Path(__file__).resolve().parent.parent

STROKE = ROBOTIQ_STROKES["2f85"]  # m, the simulated gripper's


def _box(size=(0.04, 0.10, 0.06), n=3000, seed=0):
    """Points and outward normals on a box resting on z = 0."""
    rng = np.random.default_rng(seed)
    sz = size[2]
    pts, nrm = [], []
    for axis in range(3):
        for sign in (-1, 1):
            p = rng.uniform(-0.5, 0.5, (n // 6, 3)) * size
            p[:, axis] = sign * size[axis] / 2
            pts.append(p)
            nn = np.zeros((n // 6, 3))
            nn[:, axis] = sign
            nrm.append(nn)
    p = np.concatenate(pts) + np.array([0.0, 0.0, sz / 2])
    return p, np.concatenate(nrm)


def _iron_run(write, tmp_path, steps: str, max_s: float = 120.0):
    """Run a mission on the iron scene: gripper open, arm home, the oracle model, then
    ``steps`` (tree nodes, one YAML list item a line). Returns (run, result, metrics,
    events)."""
    nodes = "".join(f"\n              {line.strip()}" for line in steps.strip().splitlines())
    path = write(
        "iron.yaml",
        f"""
        mission: iron
        world: {{backend: sim, scene: iron_shelf}}
        executive: {{rate_hz: 20, max_duration_s: {max_s}}}
        tree:
          sequence:
            children:
              - gripper: {{action: open}}
              - move_joints: {{pose: home}}
              - oracle_model: {{}}{nodes}
        """,
    )
    import support_teleport  # noqa: F401  (test-only behaviours)

    run = prepare(load(path), tmp_path / "run")
    result, metrics = execute(run)
    lines = (tmp_path / "run/events.jsonl").read_text().splitlines()
    return run, result, metrics, [json.loads(x) for x in lines]


def test_antipodal_grasps_close_across_the_narrow_side_from_above():
    pts, nrm = _box()
    grasps = sample_grasps(pts, nrm, np.zeros((0, 3)), 0.0, GripperGeometry(stroke=STROKE))
    assert grasps
    best = grasps[0]
    assert abs(best.width - 0.04) < 0.005  # across the 4 cm side (10 cm is > stroke - margin)
    assert abs(best.T_world_tcp[:3, 1] @ [1, 0, 0]) > 0.95  # closing along x
    assert best.T_world_tcp[2, 2] < -0.8  # approaching from above
    tips = (
        best.T_world_tcp[2, 3] + best.T_world_tcp[2, 2] * GripperGeometry(stroke=STROKE).pad_half_z
    )
    assert tips > 0.0  # fingertips stay above the table


def test_an_object_nearly_as_wide_as_the_stroke_is_still_grasped():
    """A 7 cm wide shoe-like block in the 8.5 cm gripper: grasped across its width with
    the fingers opened fully (the 2 cm opening margin alone found nothing)."""
    pts, nrm = _box(size=(0.07, 0.25, 0.08))
    g = GripperGeometry(stroke=STROKE)
    grasps = sample_grasps(pts, nrm, np.zeros((0, 3)), 0.0, g)
    assert grasps
    assert abs(grasps[0].width - 0.07) < 0.005
    assert grasps[0].width < g.stroke - g.min_open_margin + 1e-9


def test_both_fingertips_of_a_tilted_grasp_clear_the_table():
    """On a low block, grasps closing along a tilted axis put one finger lower than the
    TCP; the motion's safety check models it at half the stroke out, and a grasp the
    sampler gives must pass it (a low shoe's grasp was stopped by it in the approach)."""
    pts, nrm = _box(size=(0.04, 0.10, 0.03))
    g = GripperGeometry(stroke=STROKE)
    grasps = sample_grasps(pts, nrm, np.zeros((0, 3)), 0.0, g, keep=40)
    assert grasps
    for gr in grasps:
        T = gr.T_world_tcp
        lower_tip = T[2, 3] + T[2, 2] * g.pad_half_z - abs(T[2, 1]) * g.stroke / 2
        assert lower_tip >= g.table_clearance - 1e-9, lower_tip


def _heel(a=0.035, b=0.13, height=0.08, n=4000, noise_deg=35.0, seed=0):
    """An upright elliptic cylinder (a shoe's heel and walls, 7 cm wide, 26 cm long) whose
    normals are as rough as a trained splat's."""
    rng = np.random.default_rng(seed)
    t = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(0.0, height, n)
    pts = np.stack([a * np.cos(t), b * np.sin(t), z], 1)
    nrm = np.stack([np.cos(t) / a, np.sin(t) / b, np.zeros(n)], 1)
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    tilt = np.radians(rng.uniform(-noise_deg, noise_deg, n))
    nrm = np.stack([nrm[:, 0] * np.cos(tilt), nrm[:, 1] * np.cos(tilt), np.sin(tilt)], 1)
    return pts, nrm


def test_section_grasps_take_a_curved_heel_across_its_width_from_above():
    pts, nrm = _heel()
    g = GripperGeometry(stroke=STROKE)
    grasps = section_grasps(pts, nrm, np.zeros((0, 3)), 0.0, g)
    assert len(grasps) >= 4
    for gr in grasps:
        T = gr.T_world_tcp
        assert T[2, 2] < -0.99  # straight down
        assert abs(T[:3, 1] @ [1.0, 0.0, 0.0]) > 0.99  # across the narrow (x) side
        assert gr.width <= g.stroke - g.min_open_margin + 1e-9
        assert 0.0 < T[2, 3] < 0.08  # below the top, above the table
    widest = max(grasps, key=lambda gr: gr.width)
    assert abs(widest.width - 0.07) < 0.006
    # the narrower ends come too: sections spread along the long axis
    ys = [gr.T_world_tcp[1, 3] for gr in grasps]
    assert max(ys) - min(ys) > 0.05


def test_a_footprint_centre_is_the_middle_of_the_object_not_its_densest_part():
    """A place centres the held object's middle over the target's middle: a frame origin
    at the Gaussians' mean sits towards the parts the scan saw most (a shoe's heel), and
    a shoe in its rack has 2 cm to spare at either end."""
    from pogs_bt.manipulation.placing import footprint_centre

    pts, _ = _box(size=(0.28, 0.10, 0.06), n=6000)
    heel = pts[pts[:, 0] < -0.07]
    dense = np.vstack([pts, heel, heel, heel]) + np.array([0.02, -0.01, 0.0])
    assert np.linalg.norm(dense[:, :2].mean(0) - [0.02, -0.01]) > 0.02  # the mean is pulled
    assert np.allclose(footprint_centre(dense), [0.02, -0.01], atol=0.004)


@pytest.mark.parametrize("rank_by", ["pad_alignment", "score"])
def test_candidates_are_ranked_by_how_squarely_the_pads_meet_the_object(rank_by):
    """Ranked by pad alignment, every sampler contributes (sections too, where pairs are
    plenty) and the most squarely met come first; ranked by score, sections only fill
    in where the pairs run short (none here)."""
    from pogs_bt.manipulation.grasping import grasp_candidates

    pts, nrm = _box(size=(0.05, 0.14, 0.07), n=6000)
    grasps = grasp_candidates(
        pts, nrm, np.zeros((0, 3)), 0.0, 0.085, 6, 25.0, 35.0, True, 0, rank_by
    )
    sources = {g.source for g in grasps}
    assert len(grasps) >= 6
    if rank_by == "pad_alignment":
        assert "section" in sources and "antipodal" in sources, sources
        alignment = [g.terms["pad_alignment"] for g in grasps]
        assert alignment == sorted(alignment, reverse=True)
        assert alignment[0] > 0.95  # a box's flat faces, met square on
    else:
        assert "section" not in sources, sources
    with pytest.raises(ValueError, match="rank_by"):
        grasp_candidates(pts, nrm, np.zeros((0, 3)), 0.0, 0.085, 6, 25.0, 35.0, True, 0, "x")


def _frustum(half_bottom=0.04, half_top=0.02, height=0.06, n=6000, seed=0):
    """A square frustum on z = 0 (walls sloping inwards as they rise), exact normals."""
    rng = np.random.default_rng(seed)
    z = rng.uniform(0.0, height, n)
    half = half_bottom + (half_top - half_bottom) * z / height
    u = rng.uniform(-1.0, 1.0, n)
    side = rng.integers(0, 4, n)
    slope = math.atan2(half_bottom - half_top, height)  # the walls' tilt off vertical
    pts, nrm = np.zeros((n, 3)), np.zeros((n, 3))
    for k, (ax, sign) in enumerate([(0, 1), (0, -1), (1, 1), (1, -1)]):
        m = side == k
        pts[m, ax] = sign * half[m]
        pts[m, 1 - ax] = u[m] * half[m]
        pts[m, 2] = z[m]
        nrm[m, ax] = sign * math.cos(slope)
        nrm[m, 2] = math.sin(slope)
    return pts, nrm, slope


def test_a_pad_meets_a_sloped_wall_at_its_slope_and_a_square_one_square_on():
    """What a pad touches first is the outermost part under it: on walls sloping 18
    degrees inwards, the pad's lower edge on the slope (alignment cos 18 deg), on a box
    the wall itself. A heel grasped at its middle stays square under a 1 cm / 4 deg pose
    error; grasped near its narrow end the error turns the wall under the pad."""
    from pogs_bt.perception.grasping.antipodal import GripperGeometry
    from pogs_bt.perception.grasping.pad_contact import pad_alignment, robust_pad_alignment

    g = GripperGeometry(stroke=STROKE)
    down = np.eye(4)
    down[:3, :3] = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])  # y = x
    down[:3, 3] = [0.0, 0.0, 0.03]
    pts, nrm, slope = _frustum()
    assert pad_alignment(down, pts, nrm, g) == pytest.approx(math.cos(slope), abs=0.01)
    box, box_n = _box(size=(0.06, 0.06, 0.06), n=6000)
    assert pad_alignment(down, box, box_n, g) > 0.99
    heel, heel_n = _heel(noise_deg=0.0)  # 7 cm across (x), 26 cm long (y)
    middle, end = down.copy(), down.copy()
    end[1, 3] = 0.115  # 1.5 cm from the narrow end
    centre = heel.mean(0)
    assert robust_pad_alignment(middle, heel, heel_n, g, centre) > 0.99
    assert robust_pad_alignment(end, heel, heel_n, g, centre) < 0.93
    assert pad_alignment(end, heel, heel_n, g) > robust_pad_alignment(end, heel, heel_n, g, centre)


def test_section_grasps_respect_neighbours():
    """A wall of another object's Gaussians where a finger would go: no grasp there."""
    pts, nrm = _heel()
    free = section_grasps(pts, nrm, np.zeros((0, 3)), 0.0, GripperGeometry(stroke=STROKE))
    rng = np.random.default_rng(1)
    wall = np.stack(
        [np.full(3000, 0.048), rng.uniform(-0.2, 0.2, 3000), rng.uniform(0.0, 0.1, 3000)], 1
    )
    blocked = section_grasps(pts, nrm, wall, 0.0, GripperGeometry(stroke=STROKE))
    assert free and not blocked


def _reset_mission(extra: list[str]):
    return load(
        ROOT / "missions/object_reset.yaml",
        ["scene=iron_shelf", "pick=clothes iron", "model=oracle", "resets=1", *extra],
    )


@pytest.mark.slow
def test_object_reset_completes_a_reset_with_a_small_true_error(tmp_path):
    run = prepare(_reset_mission([]), tmp_path / "run")
    result, metrics = execute(run)
    assert result.exit_code == 0, result.message
    (place,) = metrics["placements"]
    assert place["ok"] and place["true_error_m"] < 0.02
    assert place["true_error_on_target_m"] < 0.03  # the shelf's tracking error included


def test_a_missed_grasp_moves_on_to_the_next_candidate(write, tmp_path):
    """The first close finds nothing between the fingers (injected): grasp opens, backs
    out and holds the object with the next candidate, then places it on the shelf."""
    path = write(
        "pick.yaml",
        """
        mission: pick
        world: {backend: sim, scene: iron_shelf}
        executive: {rate_hz: 20, max_duration_s: 120}
        tree:
          sequence:
            children:
              - gripper: {action: open}
              - move_joints: {pose: home}
              - oracle_model: {}
              - track: {rate_hz: 2, iterations: 4}
              - grasp: {name: pick, object: clothes_iron}
              - place: {name: put, onto: shelf}
        """,
    )
    run = prepare(load(path), tmp_path / "run")
    world = run.world
    real = world.gripper.contact_width
    calls = {"n": 0}

    def miss_first() -> float | None:
        calls["n"] += 1
        return None if calls["n"] == 1 else real()

    world.gripper.contact_width = miss_first
    result, metrics = execute(run)
    assert result.exit_code == 0, result.message
    assert calls["n"] >= 2
    (grasp,) = metrics["grasps"]
    assert grasp["ok"] and grasp["attempt"] >= 2, grasp
    assert grasp["true_object_held"] == "clothes iron" and grasp["true_object_right"]
    # the fingers stopped on the iron about as wide as the grasp planned it there
    assert (
        grasp["closed_width_mm"] > 0
        and abs(grasp["closed_width_mm"] - grasp["planned_width_mm"]) < 10
    ), grasp
    events = [json.loads(x) for x in (tmp_path / "run/events.jsonl").read_text().splitlines()]
    assert any(e["event"] == "grasped" and e["attempt"] >= 2 for e in events)
    # the iron really is on the shelf now (simulator truth)
    iron = world.object("clothes iron").T_world_obj
    shelf = world.object("shelf").T_world_obj
    assert iron[2, 3] > shelf[2, 3] + 0.05 and np.linalg.norm(iron[:2, 3] - shelf[:2, 3]) < 0.1


def test_a_lost_object_is_relocalised_by_the_recovery_subtree(write, tmp_path):
    """The object is teleported while tracked; the recover_tracking subtree finds it."""
    path = write(
        "lost.yaml",
        """
        mission: lost
        world: {backend: sim, scene: iron_shelf}
        executive: {rate_hz: 20, max_duration_s: 120}
        tree:
          sequence:
            children:
              - oracle_model: {}
              - track: {rate_hz: 5}
              - wait: {duration: 0.5}
              # 34 cm and 140 degrees: out of the optimiser's reach (a shorter jump, 20
              # cm, it followed by itself on some float roundings and not on others)
              - teleport_for_test: {label: clothes iron, xy: [-0.28, 0.36], yaw: 2.0}
              - wait: {duration: 1.2}
              - subtree: {file: recover_tracking, name: recover, args: {object: clothes_iron}}
              - tracking_ok: {object: clothes_iron}
        """,
    )
    from support_teleport import register  # noqa: F401  (a test-only behaviour)

    run = prepare(load(path), tmp_path / "run")
    result, metrics = execute(run)
    assert result.exit_code == 0, result.message
    events = [json.loads(x) for x in (tmp_path / "run/events.jsonl").read_text().splitlines()]
    assert (
        any(e["event"] == "relocalized" for e in events)
        or metrics["tracking"]["recoveries"]["clothes_iron"] >= 1
    )
    truth = metrics["tracking"]["truth"]["per_object"]["clothes_iron"]
    assert truth["frames"] > 5
    assert (tmp_path / "run/tracking.png").is_file()


def test_look_around_finds_a_lost_object_from_wrist_views(write, tmp_path):
    """The iron is teleported and lost; look_around takes the wrist camera to views over
    the table and the search in a wrist frame finds it (the static camera not used)."""
    path = write(
        "look.yaml",
        """
        mission: look
        world: {backend: sim, scene: iron_shelf}
        executive: {rate_hz: 20, max_duration_s: 200}
        tree:
          sequence:
            children:
              - move_joints: {pose: home}
              - oracle_model: {}
              - track: {rate_hz: 5, auto_relocalize: false}
              - wait: {duration: 0.5}
              - teleport_for_test: {label: clothes iron, xy: [-0.28, 0.36], yaw: 2.0}
              - wait: {duration: 1.5}
              - look_around: {objects: [clothes_iron], views: 4}
              - tracking_ok: {object: clothes_iron, allow_uncertain: true}
        """,
    )
    from support_teleport import register  # noqa: F401  (a test-only behaviour)

    run = prepare(load(path), tmp_path / "run")
    result, metrics = execute(run)
    assert result.exit_code == 0, result.message
    events = [json.loads(x) for x in (tmp_path / "run/events.jsonl").read_text().splitlines()]
    (looked,) = [e for e in events if e["event"] == "looked_around"]
    assert looked["found"] == {"clothes_iron": looked["views"] - 1}
    svc = run.runtime.services["tracking"]
    assert set(svc.reloc_cameras.values()) == {"wrist"}  # searched in wrist frames only
    assert svc.tracker.track("clothes_iron").recoveries >= 1
    home = run.runtime.service("robot_settings").pose("home")
    assert np.abs(run.world.robot.q - home).max() > 0.1  # the arm went to look
    truth = metrics["tracking"]["truth"]["per_object"]["clothes_iron"]
    assert truth["frames"] > 5


@pytest.mark.parametrize("moved_away", [False, True])
def test_a_close_look_corrects_an_estimate_or_says_it_is_not_there(write, tmp_path, moved_away):
    """``look``: the arm takes the wrist camera over the iron's estimate (moved 4 cm and
    20 degrees off it) and the search there puts it back on the iron. The iron
    carried 50 cm away from its estimate: the view does not confirm it, a FAILURE."""
    away = (
        "- teleport_for_test: {label: clothes iron, xy: [0.05, 0.62], yaw: 0.3}"
        if moved_away
        else "- wait: {duration: 0.1}"
    )
    run, result, metrics, events = _iron_run(
        write,
        tmp_path,
        f"""
        - track: {{rate_hz: 0.1, iterations: 4, auto_relocalize: false}}
        - wait: {{duration: 2.5}}
        - misplace_estimate_for_test: {{object: clothes_iron, dxy: [0.04, 0.0], dyaw: 0.35}}
        {away}
        - look: {{object: clothes_iron}}
        """,
    )
    (looked,) = [e for e in events if e["event"] == "looked"]
    assert looked["searched"]  # the estimate was doubtful (0.3): the view was searched
    svc = run.runtime.services["tracking"]
    assert "wrist" in set(svc.reloc_cameras.values())
    if moved_away:
        assert result.exit_code != 0
        assert not looked["found"]
        return
    assert result.exit_code == 0, result.message
    assert looked["found"] and looked["moved_m"] > 0.03, looked
    T = svc.tracker.track("clothes_iron").T_world_obj
    true = sim_truth_fn(run.runtime.services["scene_model"], run.world)()["clothes_iron"]
    dt = float(np.linalg.norm(T[:3, 3] - true[:3, 3]))
    assert dt < 0.015, dt
    assert metrics["looks"] == [{k: looked[k] for k in metrics["looks"][0]}]


def test_a_look_that_would_turn_the_estimate_more_than_allowed_is_not_taken(write, tmp_path):
    """``look`` with ``max_turn_deg``: the iron's estimate is put 4 cm and 20 degrees off;
    the look would put it back on the iron, a turn over the 10 allowed: the estimate is
    kept where it was and the look fails (a look at a placed shoe turned it 159 degrees
    where the shoe stood right, run s45t2)."""
    run, result, _metrics, events = _iron_run(
        write,
        tmp_path,
        """
        - track: {rate_hz: 0.1, iterations: 4, auto_relocalize: false}
        - wait: {duration: 2.5}
        - misplace_estimate_for_test: {object: clothes_iron, dxy: [0.04, 0.0], dyaw: 0.35}
        - look: {object: clothes_iron, max_turn_deg: 10}
        """,
    )
    assert result.exit_code != 0
    (looked,) = [e for e in events if e["event"] == "looked"]
    assert looked["found"] and looked["kept"] and looked["turned_deg"] > 10, looked
    svc = run.runtime.services["tracking"]
    T = svc.tracker.track("clothes_iron").T_world_obj
    true = sim_truth_fn(run.runtime.services["scene_model"], run.world)()["clothes_iron"]
    assert float(np.linalg.norm(T[:2, 3] - true[:2, 3])) > 0.03  # still where it was put


@pytest.mark.parametrize("limits_from", ["estimate", "placed"])
def test_a_look_at_a_placed_object_is_judged_from_where_it_was_put_down(
    limits_from, write, tmp_path
):
    """The robot put the iron down where it is; its estimate has drifted 7 cm since. A
    look with ``max_move`` 6 cm would move the estimate 7 cm: refused, measured from the
    estimate; taken, measured from where the iron was put down (``limits_from:
    placed``), which the look lands within a centimetre of (run s47_pay: a placed shoe
    tracked 5.3 cm off, seen 0.9 cm from its goal, refused by a limit from the estimate)."""
    run, result, _metrics, events = _iron_run(
        write,
        tmp_path,
        f"""
        - track: {{rate_hz: 0.1, iterations: 4, auto_relocalize: false}}
        - wait: {{duration: 2.5}}
        - remember_placed_for_test: {{object: clothes_iron}}
        - misplace_estimate_for_test: {{object: clothes_iron, dxy: [0.07, 0.0], dyaw: 0.1}}
        - look: {{object: clothes_iron, max_move: 0.06, limits_from: {limits_from}}}
        """,
    )
    (looked,) = [e for e in events if e["event"] == "looked"]
    assert looked["found"] and looked["moved_m"] > 0.06, looked
    T = run.runtime.services["tracking"].tracker.track("clothes_iron").T_world_obj
    true = sim_truth_fn(run.runtime.services["scene_model"], run.world)()["clothes_iron"]
    off = float(np.linalg.norm(T[:2, 3] - true[:2, 3]))
    if limits_from == "estimate":
        assert result.exit_code != 0 and looked["kept"], looked
        assert off > 0.06  # still where it drifted to
    else:
        assert result.exit_code == 0, result.message
        assert "kept" not in looked and looked["from_placed_m"] < 0.015, looked
        assert off < 0.015


@pytest.mark.parametrize("replan", [True, False])
def test_a_grasp_looks_with_the_wrist_camera_and_moves_with_what_it_sees(write, tmp_path, replan):
    """Before the first candidate, the arm takes the wrist camera above the iron; the
    tracker refines the iron's pose in that frame and the grasps are planned again on it
    (``replan_after_look``), or, off, follow the correction (small here: the static
    camera tracks an oracle iron well); either holds the iron."""
    path = write(
        "look_grasp.yaml",
        f"""
        mission: look_grasp
        world: {{backend: sim, scene: iron_shelf}}
        executive: {{rate_hz: 20, max_duration_s: 120}}
        tree:
          sequence:
            children:
              - gripper: {{action: open}}
              - move_joints: {{pose: home}}
              - oracle_model: {{}}
              - track: {{rate_hz: 2, iterations: 4}}
              - wait: {{duration: 1.0}}
              - grasp: {{object: clothes_iron, replan_after_look: {str(replan).lower()}}}
        """,
    )
    run = prepare(load(path), tmp_path / "run")
    result, metrics = execute(run)
    assert result.exit_code == 0, result.message
    events = [json.loads(x) for x in (tmp_path / "run/events.jsonl").read_text().splitlines()]
    (look,) = [e for e in events if e["event"] == "grasp_look"]
    assert look["found"] and look["used"] and look["moved_m"] < 0.03, look
    assert look["replanned"] == replan, look
    svc = run.runtime.services["tracking"]
    assert "wrist" in svc.reloc_cameras.values()
    (grasp,) = metrics["grasps"]
    assert grasp["ok"] and grasp["true_object_right"], grasp
    # where the iron sits in the hand, as the robot believes, against the simulator's
    held = run.runtime.belief.held
    T_tcp = run.world.tcp_pose()
    true = sim_truth_fn(run.runtime.services["scene_model"], run.world)()["clothes_iron"]
    believed = T_tcp @ held.T_tcp_obj
    assert np.linalg.norm(believed[:3, 3] - true[:3, 3]) < 0.015
    # and the safety check plans every later motion with the iron under the fingers
    payload = run.runtime.service("robot").planner.payload
    assert payload.name == "clothes_iron" and len(payload.points_tcp) >= 8
    lowest = float(np.min(T_tcp[2, :3] @ payload.points_tcp.T) + T_tcp[2, 3])
    assert run.world.table_z < lowest < true[2, 3]  # lifted clear, its bottom under its centre


@pytest.mark.parametrize("look,relooks", [(True, 1), (True, 0), (False, 0)])
def test_a_grasp_on_air_refutes_tracking_and_the_pick_subtree_tries_again(
    look, relooks, write, tmp_path
):
    """The person moves the iron while the arm reaches for it: the wrist look before the
    first candidate does not find it where planned, searches its view and sees it 20 cm
    away; the grasps are planned there and the camera looks again from above it, and the
    first grasp holds (``relooks`` 0: the grasp ends before any close and the pick's
    retry plans there). Without the look, four candidates close on air, the two left are
    not tried and grasp tells the tracker the iron is not there; the pick subtree's
    retries grasp it where it is now."""
    path = write(
        "air.yaml",
        """
        mission: air
        world: {backend: sim, scene: iron_shelf}
        executive: {rate_hz: 20, max_duration_s: 200}
        tree:
          sequence:
            children:
              - gripper: {action: open}
              - move_joints: {pose: home}
              - oracle_model: {}
              - track: {rate_hz: 2, iterations: 4}
              - parallel:
                  policy: all
                  children:
                    - subtree:
                        file: pick
                        name: pick
                        args: {object: clothes_iron,
                               candidates: 6, attempts: 3, look: LOOK, relooks: RL}
                    - sequence:
                        children:
                          - wait: {duration: 1.0}
                          - teleport_for_test: {label: clothes iron, xy: [-0.40, 0.28], yaw: 2.0}
        """.replace("LOOK", str(look).lower()).replace("RL", str(relooks)),
    )
    from support_teleport import register  # noqa: F401  (a test-only behaviour)

    run = prepare(load(path), tmp_path / "run")
    result, metrics = execute(run)
    assert result.exit_code == 0, result.message
    events = [json.loads(x) for x in (tmp_path / "run/events.jsonl").read_text().splitlines()]
    refuted = [e for e in events if e["event"] == "tracking_refuted"]
    looks = [e for e in events if e["event"] == "grasp_look"]
    if look:  # not where planned: the look searched its view and saw it elsewhere
        first = looks[0]
        assert first["found"] and first["searched"] and not first["used"], first
        assert first["moved_m"] > 0.05, first
        assert first["relooked"] == (relooks > 0), first
    if look and relooks:  # planned where seen, looked at again there, and held
        assert looks[1]["used"] and not looks[1]["relooked"], looks
        assert looks[1]["moved_m"] < 0.02, looks
        assert looks[1]["true_error_cm"] < 2.0, looks  # the simulator's truth, kept apart
        assert metrics["grasps"][0]["ok"], metrics["grasps"]
        assert not refuted
    elif look:
        assert "a retry plans on that" in metrics["grasps"][0]["why"]
        assert "closed" not in metrics["grasps"][0]["why"]  # ended before any close
    else:  # four candidates closed on air, and the other two (same pose) were not tried
        assert refuted
        assert refuted[0]["empty_closes"] == 4, refuted
        why = metrics["grasps"][0]["why"]
        assert why.endswith("4 candidates closed on air: the pose is off"), why
    oks = [g["ok"] for g in metrics["grasps"]]
    # the first plan was made before the move; a retry holds it (the tracker's yaw on the
    # iron can drift while the arm reaches, so one more retry is allowed)
    if not (look and relooks):
        assert oks[0] is False and oks[-1] is True and len(oks) <= 3, oks
    assert run.world.held is not None and run.world.held.label == "clothes iron"


def test_an_estimate_inside_a_neighbour_is_told_from_one_beside_it():
    """Refuting an estimate because all its grasps hit a neighbour is right when it is
    inside or under that neighbour, wrong when the object merely stands beside it."""
    from pogs_bt.manipulation.grasping import interpenetrates

    pts, _ = _box(size=(0.04, 0.10, 0.06))
    shelf, _ = _box(size=(0.30, 0.24, 0.12), n=6000)
    assert interpenetrates(pts, shelf)  # inside the shelf's volume of points
    beside = shelf + np.array([0.0, 0.0 + 0.05 + 0.12 + 0.02, 0.0])  # 2 cm clear of it
    assert not interpenetrates(pts, beside)
    assert not interpenetrates(pts, np.zeros((0, 3)))


@pytest.mark.parametrize("relooks", [1, 0])
def test_a_look_at_an_object_tracked_far_off_searches_and_the_retry_plans_on_what_it_saw(
    relooks, write, tmp_path
):
    """The iron's estimate is put 10 cm and 60 degrees off (uncertain): the wrist look
    searches its view instead of refining the wrong pose (refined from 11 cm / 50 deg, a
    shoe was taken 9.7 cm off; searched, 1.1 cm), finds the iron far from where the grasps
    were planned, ends the grasp before any close, and the pick's retry grasps the iron.
    (The search finds it half turned and tilted 9 degrees, 0.8 cm off; the retry's look
    stands it and turns it right, 0.5 cm / 2 deg, which moves that retry's grasps 30
    degrees: it too ends to replan, and the third attempt grasps.) With ``relooks`` 1 the
    grasp plans where the search saw it and looks again there itself, the first attempt
    holding."""
    _run, result, metrics, events = _iron_run(
        write,
        tmp_path,
        """
        - track: {rate_hz: 2, iterations: 4, auto_relocalize: false}
        - wait: {duration: 1.0}
        - misplace_estimate_for_test: {object: clothes_iron, dxy: [0.07, -0.07], dyaw: 1.05}
        - subtree: {file: pick, args: {object: clothes_iron, candidates: 2, relooks: RELOOKS}}
        """.replace("RELOOKS", str(relooks)),
        max_s=200,
    )
    assert result.exit_code == 0, result.message
    looks = [e for e in events if e["event"] == "grasp_look"]
    assert looks[0]["searched"] and looks[0]["found"], looks
    assert looks[0]["moved_m"] > 0.05 and not looks[0]["used"], looks
    assert looks[0]["relooked"] == bool(relooks), looks
    grasps = metrics["grasps"]
    if relooks:
        assert looks[1]["found"] and not looks[1]["searched"], looks
    else:
        assert not grasps[0]["ok"] and "a retry plans on that" in grasps[0]["why"], grasps
        assert "closed" not in grasps[0]["why"]  # ended before any close
    assert grasps[-1]["ok"] and grasps[-1]["true_object_right"], grasps
    assert not [e for e in events if e["event"] == "tracking_refuted"]


@pytest.mark.parametrize("guarded", [True, False])
def test_a_guarded_place_stops_at_contact_when_the_hand_believes_the_object_too_high(
    guarded, write, tmp_path
):
    """The robot believes the held iron 2.5 cm higher in its hand than it is. Lowered to
    the believed height, the iron goes 2.5 cm into the table (the simulator records it;
    a real arm would hit the table); the guarded touch-down stops at contact instead."""
    run, result, metrics, events = _iron_run(
        write,
        tmp_path,
        f"""
        - grasp: {{object: clothes_iron, look: false}}
        - bias_held_for_test: {{dz: 0.025}}
        - place: {{onto: table, guarded: {str(guarded).lower()}}}
        """,
    )
    assert result.exit_code == 0, result.message
    sim = metrics["simulator"]
    (placed,) = [e for e in events if e["event"] == "placed"]
    if guarded:
        assert sim["held_object_in_table"] == 0, sim
        assert placed["contact_dz_m"] == pytest.approx(0.025, abs=0.006), placed
    else:
        assert sim["held_object_in_table"] == 1 and sim["max_depth_cm"] > 1.4, sim  # 2.5 - drop
        assert "contact_dz_m" not in placed
    iron = run.world.object("clothes iron")
    assert abs(iron.T_world_obj[2, 3] - run.world.table_z) < 0.05  # on the table, at rest


def test_a_put_back_spot_taken_by_another_object_moves_to_the_nearest_clear_one():
    """The scan spot has another object on it now: the nearest spot clear of it by the
    clearance is chosen, inside the table; a free spot is kept as it is; a table with no
    room says so."""
    from pogs_bt.manipulation.placing import free_spot

    footprint, _ = _box(size=(0.20, 0.08, 0.06))  # an iron-sized footprint, 20 x 8 cm
    bounds = (np.array([-0.5, -0.5]), np.array([0.5, 0.5]))
    xy = np.array([0.0, 0.0])
    assert np.allclose(free_spot(footprint, np.zeros((0, 3)), xy, 0.0, bounds), xy)
    other, _ = _box(size=(0.12, 0.12, 0.05))  # a jigsaw on the spot
    spot = free_spot(footprint, other, xy, 0.0, bounds)
    assert spot is not None and np.linalg.norm(spot - xy) > 0.05
    turned = footprint[:, :2] + spot
    gap = np.min(np.linalg.norm(turned[:, None, :] - other[None, :, :2], axis=2))
    assert gap > 0.02
    assert np.linalg.norm(spot - xy) <= 0.20  # the nearest ring that clears, not far away
    tight = (np.array([-0.12, -0.06]), np.array([0.12, 0.06]))  # only the taken spot fits
    assert free_spot(footprint, other, xy, 0.0, tight) is None


@pytest.mark.parametrize(
    ("dz", "said"), [(0.06, "touched something"), (-0.08, "no contact down to 6 cm")]
)
def test_a_touch_down_far_from_the_believed_surface_is_not_released(dz, said, write, tmp_path):
    """The hand believes the iron 6 cm higher than it is: contact comes 6 cm above where
    the surface should be (as if something stood under it); believed 8 cm lower: no
    contact down to 3 cm under the surface, then (the next candidates) down to 6 cm.
    Either way the place fails and keeps it."""
    run, result, metrics, _events = _iron_run(
        write,
        tmp_path,
        f"""
        - grasp: {{object: clothes_iron, look: false}}
        - bias_held_for_test: {{dz: {dz}}}
        - place: {{onto: table}}
        """,
    )
    assert result.exit_code != 0
    (why,) = set(metrics["place_failures"])
    assert said in why and "not released" in why, why
    assert run.world.held is not None and run.world.held.label == "clothes iron"
    if dz < 0:  # (believed 6 cm too high, the fast part of the lowering meets the table)
        assert metrics["simulator"]["held_object_in_table"] == 0


def test_after_a_touch_down_that_met_nothing_the_next_goes_deeper(write, tmp_path):
    """Believed 5 cm lower in the hand than it is (a shoe 3.7 cm, run s34): the first
    touch-down meets nothing down to 3 cm under the surface; the next candidate goes on
    to 6 cm, still force-guarded, touches the table there and releases."""
    run, result, metrics, events = _iron_run(
        write,
        tmp_path,
        """
        - grasp: {object: clothes_iron, look: false}
        - bias_held_for_test: {dz: -0.05}
        - place: {onto: table}
        """,
    )
    assert result.exit_code == 0, result.message
    (placed,) = [e for e in events if e["event"] == "placed"]
    assert placed["contact_dz_m"] == pytest.approx(-0.05, abs=0.006), placed
    assert run.world.held is None and metrics["simulator"]["held_object_in_table"] == 0
    assert not run.runtime.service("robot").planner.payload  # released with the iron


def test_a_place_found_taken_by_touch_is_avoided_by_the_next_put_back(write, tmp_path):
    """Contact well above the table (here: the hand believes the iron 6 cm higher than it
    is, as if it stood on something) marks that footprint taken; the retry's free spot
    keeps clear of it instead of touching down on the same thing again."""
    run, result, _metrics, events = _iron_run(
        write,
        tmp_path,
        """
        - grasp: {object: clothes_iron, look: false}
        - bias_held_for_test: {dz: 0.06}
        - selector: {children: [{place: {onto: table}}, {place: {onto: table}}]}
        """,
    )
    assert result.exit_code != 0  # the bias stays: every spot "touches" early
    occupied = [e for e in events if e["event"] == "spot_occupied"]
    moved = [e for e in events if e["event"] == "spot_taken"]
    first = np.array(occupied[0]["xy"])
    assert moved, "the second place kept the spot the first found taken"
    chose = np.array(moved[-1]["chose"])
    assert np.linalg.norm(chose - first) > 0.08  # clear of the iron's own footprint there
    assert any(np.linalg.norm(np.array(e["xy"]) - chose) < 1e-3 for e in occupied)
    assert len(run.runtime.belief.occupied_spots) == len(occupied)
    # within one place, the candidate after a taken touch-down goes to another spot
    # (not the same spot turned), holding the object all along
    spots = [np.array(e["xy"]) for e in occupied]
    assert len(spots) >= 3
    assert all(np.linalg.norm(a - b) > 0.08 for a, b in itertools.pairwise(spots))


@pytest.mark.parametrize("misplaced", [False, True])
def test_no_grasp_where_tracked_looks_before_giving_up(misplaced, write, tmp_path):
    """No grasp on the object as tracked (a sampler made too strict here): the wrist
    camera looks first. Tracked where it is, the grasp fails honestly and nothing is
    refuted; tracked 25 cm off (a look-alike), the look does not see it there and the
    estimate is refuted, so the tree's retry searches instead of failing the same way."""
    misplace = (
        "- misplace_estimate_for_test: {object: clothes_iron, dxy: [0.0, 0.25]}"
        if misplaced
        else "- wait: {duration: 0.1}"
    )
    run, result, metrics, events = _iron_run(
        write,
        tmp_path,
        f"""
        - track: {{rate_hz: 2, iterations: 4, auto_relocalize: false}}
        - wait: {{duration: 1.0}}
        {misplace}
        - grasp: {{object: clothes_iron, cone_deg: 0.01, wider_cone_deg: 0.01, sections: false}}
        """,
    )
    assert result.exit_code != 0
    (look,) = [e for e in events if e["event"] == "grasp_look"]
    refuted = [e for e in events if e["event"] == "tracking_refuted"]
    (grasp,) = metrics["grasps"]
    if misplaced:
        assert not look["found"], look
        assert refuted and refuted[0]["why"] == "the wrist camera did not see it there"
    else:
        assert look["found"] and look["used"], look
        assert "no antipodal grasp found" in grasp["why"] and not refuted, grasp
    assert run.world.gripper.width() > 0.05  # never closed


def test_a_correction_is_judged_by_the_grasp_it_moves_fingers_swapped_the_same():
    """The wrist camera saw the iron half turned from the static camera's estimate (run
    i22, twice): about a grasp at its middle, that is the grasp as planned with the
    fingers swapped; about a grasp 5 cm off the middle it moves the grasp 10 cm."""
    import math

    from pogs_bt.geometry import rot_z
    from pogs_bt.manipulation.grasping import grasp_shift, same_grip_nearest

    down = np.diag([1.0, -1.0, -1.0])  # top-down: tool z along world -z
    centre = np.array([-0.5, 0.1, 0.06])
    half = np.eye(4)
    half[:3, :3] = rot_z(math.pi)
    half[:3, 3] = centre - half[:3, :3] @ centre
    grip = np.eye(4)
    grip[:3, :3] = rot_z(0.3) @ down
    grip[:3, 3] = centre + np.array([0.0, 0.0, 0.05])
    moved, turned = grasp_shift(half, grip)
    assert moved < 1e-9 and turned < 1e-6, (moved, turned)
    off = grip.copy()
    off[:3, 3] += [0.05, 0.0, 0.0]
    moved, _ = grasp_shift(half, off)
    assert moved == pytest.approx(0.10, abs=1e-9)
    # a small turn stays a small turn (no swap), and the swapped grip is the nearer one
    small = np.eye(4)
    small[:3, :3] = rot_z(math.radians(10))
    small[:3, 3] = centre - small[:3, :3] @ centre
    assert grasp_shift(small, grip)[1] == pytest.approx(10.0, abs=1e-6)
    swapped = same_grip_nearest(half @ grip, grip)
    assert swapped[:3, 0] @ grip[:3, 0] > 0.99 and swapped[:3, 2] @ grip[:3, 2] > 0.99
    # a side grasp turned half round about world up is not the same grasp
    side = np.eye(4)
    side[:3, :3] = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])
    side[:3, 3] = centre
    assert grasp_shift(half, side)[1] > 170

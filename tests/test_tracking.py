"""The tracker on an oracle scene model (true meshes): follows, notices losses, re-finds."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import torch

from pogs_bt.clock import SimClock
from pogs_bt.geometry import exp_so3, pose_error, yaw_of, yaw_pose
from pogs_bt.motion.config import RobotSettings
from pogs_bt.perception.tracking.search import ObjectSearch
from pogs_bt.perception.tracking.tracker import LOST, TRACKING, Hint, Tracker, TrackerConfig
from pogs_bt.sim.oracle_model import oracle_model
from pogs_bt.sim.truth import sim_truth_fn
from pogs_bt.sim.world import SimSettings, SimWorld


@pytest.fixture(scope="module")
def setup():
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="iron_shelf"), seed=0)
    model = oracle_model(world)
    return clock, world, model


def _frame(clock, world, tracker, dt=0.2):
    clock.advance(dt)
    f = world.cameras["static"].read()
    return tracker.observe(f, f.depth)


def _errors(tracker, truth):
    true = truth()
    return {t.name: pose_error(t.T_world_obj, true[t.name]) for t in tracker.tracks}


def test_tracker_follows_a_moved_object_then_finds_it_again_after_a_jump(setup):
    clock, world, model = setup
    truth = sim_truth_fn(model, world)
    tracker = Tracker(model)
    started = tracker.start(_frame(clock, world, tracker))
    assert all(started.values()), started
    for name, (dt, dr) in _errors(tracker, truth).items():
        assert dt < 0.015 and math.degrees(dr) < 8, (name, dt, dr)

    iron = world.object("clothes iron")
    T0 = iron.T_world_obj.copy()
    for k in range(1, 5):  # 1 cm and 2 degrees a frame
        iron.T_world_obj = yaw_pose(
            T0[0, 3] - 0.01 * k, T0[1, 3] + 0.005 * k, T0[2, 3], yaw_of(T0) + math.radians(2 * k)
        )
        tracker.step(_frame(clock, world, tracker))
    dt, dr = _errors(tracker, truth)["clothes_iron"]
    assert dt < 0.02 and math.degrees(dr) < 15, (dt, dr)
    assert tracker.track("clothes_iron").state == TRACKING

    # teleported out of the tracker's reach (34 cm and 140 degrees): it must read lost,
    # not keep a wrong pose. (20 cm is not out of reach: from (-0.40, 0.28) the optimiser
    # sometimes follows the iron there by itself, as float rounding has it.)
    iron.T_world_obj = yaw_pose(-0.28, 0.36, T0[2, 3], 2.0)
    for _ in range(4):
        obs = _frame(clock, world, tracker)
        tracker.step(obs)
    assert tracker.track("clothes_iron").state == LOST
    found = tracker.relocalize(obs)
    assert found == {"clothes_iron": True}
    for _ in range(2):  # the found pose is then tracked like any other
        tracker.step(_frame(clock, world, tracker))
    dt, dr = _errors(tracker, truth)["clothes_iron"]
    assert dt < 0.025, dt
    assert tracker.track("clothes_iron").recoveries == 1


def test_confidence_separates_right_from_wrong_poses(setup):
    clock, world, model = setup
    tracker = Tracker(model)
    obs = _frame(clock, world, tracker)
    truth = sim_truth_fn(model, world)()
    right = [truth[t.name] for t in tracker.tracks]
    wrong = [T.copy() for T in right]
    for T in wrong:
        T[:3, 3] += [0.12, -0.1, 0.0]
    good = [e["confidence"] for e in tracker.fit.assess(obs, right)]
    bad = [e["confidence"] for e in tracker.fit.assess(obs, wrong)]
    assert min(good) >= tracker.cfg.confident, good
    assert max(bad) < tracker.cfg.lost_below, bad
    assert all(0.0 <= c <= 1.0 for c in good + bad)


def test_icp_baseline_runs_on_the_same_observations(setup):
    from pogs_bt.perception.tracking.icp import ICPTracker

    clock, world, model = setup
    tracker = Tracker(model)
    icp = ICPTracker(model)
    obs = _frame(clock, world, tracker)
    poses = icp.step(obs.points)
    truth = sim_truth_fn(model, world)()
    errs = [pose_error(P, truth[n])[0] for P, n in zip(poses, icp.names, strict=True)]
    assert np.median(errs) < 0.05, errs


def test_an_object_put_down_stays_where_it_was_put():
    """The arm lowers the iron (its motion is the hint), lets go: the track must not go on
    sinking at the lowering speed (the constant-velocity warm start)."""
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="iron_shelf"), seed=0)
    model = oracle_model(world)
    truth = sim_truth_fn(model, world)
    tracker = Tracker(model)
    tracker.start(_frame(clock, world, tracker))
    iron = world.object("clothes iron")
    T0 = iron.T_world_obj.copy()
    for dz in (0.05, 0.10, 0.15, 0.10, 0.05, 0.0):  # lifted and put down, 5 cm a frame
        iron.T_world_obj = T0.copy()
        iron.T_world_obj[2, 3] += dz
        tracker.step(_frame(clock, world, tracker), {"clothes_iron": truth()["clothes_iron"]})
    for _ in range(3):
        tracker.step(_frame(clock, world, tracker))
    dt, _ = _errors(tracker, truth)["clothes_iron"]
    assert dt < 0.015, dt
    assert tracker.track("clothes_iron").state == TRACKING


def test_two_estimates_in_one_place_lose_the_less_confident(setup):
    clock, world, model = setup
    tracker = Tracker(model)
    truth = sim_truth_fn(model, world)
    tracker.start(_frame(clock, world, tracker))
    iron, jigsaw = tracker.track("clothes_iron"), tracker.track("jigsaw")
    # the jigsaw's estimate slides onto the iron (what a tracker that lost its object does)
    T = truth()["clothes_iron"].copy()
    T[2, 3] = jigsaw.T_world_obj[2, 3]
    jigsaw.T_world_obj = jigsaw.T_prev = T
    tracker.step(_frame(clock, world, tracker))
    assert jigsaw.state == LOST and iron.state != LOST


def test_one_place_check_allows_stacking_and_touching_not_sharing(setup):
    """The geometry behind 'two estimates in one place' and the search's exclusion."""
    _clock, _world, model = setup
    tracker = Tracker(model)
    names = [t.name for t in tracker.tracks]
    g, h = names.index("clothes_iron"), names.index("shelf")
    shelf = tracker.T0[h]
    same = shelf.copy()
    same[2, 3] = tracker.T0[g][2, 3]  # the iron's height, at the shelf's place: shared
    assert tracker.relations.overlap(g, same, h, shelf)
    on_top = shelf.copy()
    on_top[2, 3] = shelf[2, 3] + 0.5 * model.objects[h].size[2] + 0.5 * model.objects[g].size[2]
    assert not tracker.relations.overlap(g, on_top, h, shelf)  # stacked: what place does
    beside = shelf.copy()
    beside[0, 3] += 0.5 * (model.objects[h].size[0] + model.objects[g].size[0])
    beside[2, 3] = tracker.T0[g][2, 3]
    assert not tracker.relations.overlap(g, beside, h, shelf)  # touching side by side


def test_state_thresholds_scale_with_the_objects_reference_confidence(setup):
    """An object the model never explains well (a rack's thin legs in stereo) gets lower
    bars, down to half; one explained well keeps the configured ones."""
    _clock, _world, model = setup
    tracker = Tracker(model)
    tr = tracker.tracks[0]
    c = tracker.cfg
    tr.reference = 0.9
    assert tracker.thresholds(tr) == (c.confident, c.lost_below)
    tr.reference = 0.45
    confident, lost_below = tracker.thresholds(tr)
    assert confident == pytest.approx(c.confident * 0.45 / c.reference_full)
    assert lost_below == pytest.approx(c.lost_below * 0.45 / c.reference_full)
    tr.reference = 0.05
    assert tracker.thresholds(tr) == pytest.approx(
        (c.confident * c.reference_floor, c.lost_below * c.reference_floor)
    )
    tr.state, tr.reference = "tracking", 0.45
    tracker.update_state(tr, {"confidence": 0.32, "visible": 1.0}, 0.0)
    assert tr.state == "tracking"  # 0.32 is confident for this object, not for a box


def test_a_pose_whose_appearance_is_not_the_objects_is_not_trusted(setup):
    """Geometry alone took a look-alike (the jigsaw found inside the shelf's footprint at
    0.48): where the model's features explained the object at the start, a pose whose
    features do not is not the object, however well its depth fits; with a model whose
    features never did, geometry alone decides."""
    clock, world, model = setup
    tracker = Tracker(model)
    tracker.start(_frame(clock, world, tracker))
    g = next(i for i, t in enumerate(tracker.tracks) if t.name == "jigsaw")
    tr = tracker.tracks[g]
    c = tracker.cfg
    assert tr.reference_features >= c.feature_evidence_min  # oracle colours explain it
    obs = _frame(clock, world, tracker)
    truth = sim_truth_fn(model, world)()
    right = [truth[t.name] for t in tracker.tracks]
    inside_shelf = [T.copy() for T in right]
    shelf = truth["shelf"]
    inside_shelf[g][:2, 3] = shelf[:2, 3] + [-0.08, -0.08]
    ev_right = tracker.fit.assess(obs, right)[g]
    ev_wrong = tracker.fit.assess(obs, inside_shelf)[g]
    assert not tracker.unlike(tr, ev_right, obs), ev_right
    assert tracker.unlike(tr, ev_wrong, obs), ev_wrong
    # another camera's view: appearance differs by view, the references do not apply
    assert not tracker.unlike(tr, ev_wrong, dataclasses.replace(obs, source="wrist"))

    # confident by geometry but unlike: uncertain, then lost after lost_after frames
    tr.state, tr.low_frames = TRACKING, 0
    looks_fine = {**ev_wrong, "confidence": 0.9, "visible": 1.0}
    tracker.update_state(tr, looks_fine, 0.0, appearance=False)  # a wrist frame
    assert tr.state == TRACKING
    for k in range(c.lost_after):
        tracker.update_state(tr, looks_fine, 0.0)
        assert tr.state == (LOST if k == c.lost_after - 1 else "uncertain"), (k, tr.state)
    # a model whose features never explained the object: geometry decides
    tr.state, tr.low_frames, tr.reference_features = TRACKING, 0, 0.1
    tracker.update_state(tr, looks_fine, 0.0)
    assert tr.state == TRACKING


def _wrist_look_at(world, tracker, name):
    """A wrist frame from 42 cm above ``name`` (as the pre-grasp look takes it)."""
    from pogs_bt.motion.config import RobotSettings
    from pogs_bt.motion.robot_shape import robot_parts
    from pogs_bt.perception.scan_plan import look_down_joints
    from pogs_bt.perception.self_filter import robot_pixels

    g = next(i for i, t in enumerate(tracker.tracks) if t.name == name)
    planner = RobotSettings().planner(world.robot.kin)
    centre = tracker.shapes.centre(g, tracker.tracks[g].T_world_obj)
    q0 = world.robot.q.copy()
    q = look_down_joints(
        world.robot.kin, q0, planner.limits, planner.finger_half_width, centre, 0.42
    )
    assert q is not None
    world.robot.q = q
    world.clock.advance(0.2)
    f = world.cameras["wrist"].read()
    K = f.intrinsics
    parts = robot_parts(world.robot.kin, world.robot.q, world.gripper.width())
    robot = robot_pixels(parts, f.T_world_camera, K.K, K.width, K.height, f.depth)
    world.robot.q = q0
    return tracker.observe(f, f.depth, exclude=robot)


@pytest.mark.parametrize(("half_turn", "tilt_deg"), [(True, 0.0), (False, 0.0), (True, 25.0)])
def test_a_close_look_finds_an_object_tracked_half_turned(half_turn, tilt_deg):
    """From the static camera a near-symmetric object half turned fits about as well as
    the truth; the close look before a grasp (refine, wrist camera) tries the half turn
    too and takes it where clearly more confident. (The iron where the scene has it.)
    Tracked half turned and tilted 25 degrees (tier 2 run i25t2: the iron standing on
    the table), the look tries it levelled and levelled half turned."""
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="iron_shelf"), seed=0)
    model = oracle_model(world)
    tracker = Tracker(model, TrackerConfig(refine_half_turn=half_turn))
    tracker.start(_frame(clock, world, tracker))
    truth = sim_truth_fn(model, world)
    g = next(i for i, t in enumerate(tracker.tracks) if t.name == "clothes_iron")
    tr = tracker.tracks[g]
    T = truth()["clothes_iron"]
    half = np.eye(4)
    half[:3, :3] = exp_so3(np.array([0.0, 0.0, math.pi]))
    centre = tracker.shapes.centre(g, T)
    half[:3, 3] = centre - half[:3, :3] @ centre
    tilt = np.eye(4)
    tilt[:3, :3] = exp_so3(np.array([math.radians(tilt_deg), 0.0, 0.0]))
    tilt[:3, 3] = centre - tilt[:3, :3] @ centre
    tr.T_world_obj = tr.T_prev = tilt @ half @ T
    found = tracker.refine(_wrist_look_at(world, tracker, "clothes_iron"), ["clothes_iron"])
    dt, dr = pose_error(tr.T_world_obj, truth()["clothes_iron"])
    if half_turn:
        assert found["clothes_iron"] and tracker.close_look.half_turns_found == 1
        assert tracker.close_look.levelled_found == (1 if tilt_deg else 0)
        assert dt < 0.02 and math.degrees(dr) < 10, (dt, math.degrees(dr))
    else:  # the refinement alone stays where it started
        assert math.degrees(dr) > 150, math.degrees(dr)


@pytest.mark.parametrize(("dz", "taken"), [(0.005, True), (-0.033, False)])
def test_a_half_turn_that_sank_or_rose_is_not_taken(setup, dz, taken):
    """A turn about up keeps an object's height: a half-turned candidate that fits
    better only after sinking 3.3 cm (a shoe in its rack, into the rack's floor, run s33)
    is not the object. The fit and its evidence are stubbed: this is the rule alone."""
    _clock, _world, model = setup
    tracker = Tracker(model)
    g = [t.name for t in tracker.tracks].index("clothes_iron")
    poses = [t.T_world_obj.copy() for t in tracker.tracks]

    def fit(obs, trial, moving, iterations, standing=()):
        out = [T.copy() for T in trial]
        out[g][2, 3] += dz
        return out, 0.0

    def evidence(obs, poses):
        return [{"confidence": 0.9, "features": 0.7, "visible": 1.0}] * tracker.G

    tracker.fit.optimise, tracker.fit.assess = fit, evidence
    tracker.fit.best_shift = lambda obs, g, T: (0.0, T)  # the start's shift: none here
    refined = [T.copy() for T in poses]
    ev = [{"confidence": 0.5, "features": 0.7, "visible": 1.0} for _ in poses]
    tracker.close_look.half_turn_check(None, g, poses, refined, ev)
    assert (tracker.close_look.half_turns_found == 1) == taken
    assert (math.degrees(pose_error(refined[g], poses[g])[1]) > 170) == taken


def _turned_in_the_fingers(with_axis: bool) -> tuple[float, int]:
    """The drill lifted (its motion the hint), then turned 30 degrees about its grip axis
    in one frame and held there: the rotation error (degrees) after four more frames,
    and how many turns the search found."""
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="drill_servo"), seed=0)
    model = oracle_model(world)
    truth = sim_truth_fn(model, world)
    tracker = Tracker(model)
    tracker.start(_frame(clock, world, tracker))
    drill = world.object("drill")
    lift = np.eye(4)
    lift[2, 3] = 0.05
    track = tracker.track("drill")
    for _ in range(2):
        drill.T_world_obj = lift @ drill.T_world_obj
        tracker.step(_frame(clock, world, tracker), {"drill": lift @ track.T_world_obj})
    T_lifted = drill.T_world_obj.copy()
    pivot, axis = T_lifted[:3, 3] + [0.0, 0.0, 0.03], T_lifted[:3, 1].copy()
    turn = np.eye(4)
    turn[:3, :3] = exp_so3(axis * math.radians(30.0))
    turn[:3, 3] = pivot - turn[:3, :3] @ pivot
    drill.T_world_obj = turn @ T_lifted
    for _ in range(4):  # the arm is still: the carried pose is the last one
        last = track.T_world_obj.copy()
        hint = Hint(last, pivot=pivot, axis=axis) if with_axis else last
        tracker.step(_frame(clock, world, tracker), {"drill": hint})
    _, rot = pose_error(track.T_world_obj, truth()["drill"])
    return math.degrees(rot), tracker.turns_found


def test_a_tool_turned_in_the_fingers_is_found_by_the_turn_search():
    """Measured in the servo mission: a 30-degree turn in the gripper left the optimiser
    in a local minimum ~20 degrees off for seconds. With the grip axis in the hint, the
    turns about it are searched and the error closes."""
    searched, found = _turned_in_the_fingers(with_axis=True)
    plain, none_found = _turned_in_the_fingers(with_axis=False)
    assert found >= 1 and none_found == 0
    assert searched < 8.0, searched
    assert searched < plain, (searched, plain)


def test_a_refuted_place_is_not_searched_again():
    """A grasp closed on air where the iron was tracked: it is lost, and a search may not
    put it back there (here the place is its true one, so the search must look past the
    best-scoring pose in the scene), until the refutation expires."""
    clock = SimClock()  # a world of its own: the shared one has objects moved by others
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="iron_shelf"), seed=0)
    model = oracle_model(world)
    tracker = Tracker(model)
    tracker.start(_frame(clock, world, tracker))
    iron = tracker.track("clothes_iron")
    assert iron.state == TRACKING
    where = iron.T_world_obj[:3, 3].copy()
    obs = _frame(clock, world, tracker)
    tracker.refute("clothes_iron", where, obs.t)
    assert iron.state == LOST and iron.losses == 1
    found = tracker.relocalize(obs, ["clothes_iron"])["clothes_iron"]
    away = np.linalg.norm(iron.T_world_obj[:2, 3] - where[:2])
    assert (found and away >= tracker.cfg.refuted_radius) or (not found and iron.state == LOST)
    later = _frame(clock, world, tracker, dt=tracker.cfg.refuted_for_s + 1.0)
    assert tracker.relocalize(later, ["clothes_iron"])["clothes_iron"]
    assert np.linalg.norm(iron.T_world_obj[:3, 3] - where) < 0.02  # found at home again
    elsewhere = _frame(clock, world, tracker)  # refuting a place it is not at: still tracked
    tracker.refute("clothes_iron", where + np.array([0.3, 0.0, 0.0]), elsewhere.t)
    assert iron.state == TRACKING


def test_the_held_objects_warm_start_moves_with_the_arm_and_names_the_grip_axis(write, tmp_path):
    """After a grasp, the tracking warm start for the held drill is its last tracked pose
    carried by the arm's motion since that frame (not reset to the grasp-time grip), with
    the grip axis (TCP y through the TCP) for the turn search."""
    from pogs_bt.behaviors.tracking import Track
    from pogs_bt.mission import load
    from pogs_bt.runner import execute, prepare

    path = write(
        "hold.yaml",
        """
        mission: hold
        world: {backend: sim, scene: drill_servo}
        executive: {rate_hz: 20, max_duration_s: 60}
        tree:
          sequence:
            children:
              - gripper: {action: open}
              - move_joints: {pose: home}
              - oracle_model: {}
              - track: {rate_hz: 5, objects: [drill]}
              - grasp: {object: drill, lift: 0.15}
        """,
    )
    run = prepare(load(path), tmp_path / "run")
    result, _ = execute(run)
    assert result.exit_code == 0, result.message
    (track,) = [
        b
        for b in run.executive.root.iterate()
        if isinstance(b, Track) and b.params().action == "start"
    ]
    robot = run.runtime.service("robot")
    tracked = run.runtime.services["tracking"].tracker.track("drill")
    tracked.state = TRACKING
    first = track.held_hint()["drill"]  # the carried pose starts from this frame's TCP
    T_tcp = robot.kin.fk(robot.state().q)
    assert isinstance(first, Hint)
    np.testing.assert_allclose(first.axis, T_tcp[:3, 1])
    np.testing.assert_allclose(first.pivot, T_tcp[:3, 3])
    # as if tracking had found the tool turned in the fingers: about the grip axis, through
    # the TCP
    turn = np.eye(4)
    turn[:3, :3] = exp_so3(T_tcp[:3, 1] * 0.3)
    turn[:3, 3] = T_tcp[:3, 3] - turn[:3, :3] @ T_tcp[:3, 3]
    turned = turn @ tracked.T_world_obj
    tracked.T_world_obj = turned
    robot.q = robot.q + np.array([0.05, 0.0, 0.0, 0.0, 0.0, 0.0])  # the arm moves on
    T_now = robot.kin.fk(robot.state().q)
    carried = track.held_hint()["drill"].T_world_obj
    np.testing.assert_allclose(carried, T_now @ np.linalg.inv(T_tcp) @ turned, atol=1e-9)
    grip = T_now @ run.runtime.belief.held.T_tcp_obj
    assert pose_error(carried, grip)[1] > 0.25  # the turn is kept, not reset to the grip

    # an estimate that drifted off the fingers (15 cm along the tool) is not carried on:
    # the warm start goes back to the grasp's grip
    drifted = turned.copy()
    drifted[:3, 3] += 0.15 * turned[:3, 0]
    tracked.T_world_obj = drifted
    regrips = track.regrips
    back = track.held_hint()["drill"].T_world_obj
    np.testing.assert_allclose(back, T_now @ run.runtime.belief.held.T_tcp_obj)
    assert track.regrips == regrips + 1


def test_a_held_object_may_turn_about_the_grip_axis_not_slide_or_tilt_off_it():
    from pogs_bt.perception.tracking.warm_start import grip_offset

    T_tcp = np.eye(4)
    T_tcp[:3, :3] = exp_so3(np.array([0.3, -0.2, 1.0]))
    T_tcp[:3, 3] = [-0.5, 0.1, 0.3]
    T_tcp_obj = yaw_pose(0.02, -0.01, -0.15, 0.4)  # the object hangs below the fingers
    T_obj = T_tcp @ T_tcp_obj

    def about(axis, deg, pivot):
        M = np.eye(4)
        M[:3, :3] = exp_so3(np.asarray(axis) * math.radians(deg))
        M[:3, 3] = pivot - M[:3, :3] @ pivot
        return M

    def offset(T):
        return grip_offset(T, T_tcp, T_tcp_obj)

    assert offset(T_obj) == pytest.approx((0.0, 0.0), abs=1e-6)
    for deg in (-45, 30, 90):  # turned in the fingers: any angle
        assert offset(about(T_tcp[:3, 1], deg, T_tcp[:3, 3]) @ T_obj) == pytest.approx(
            (0.0, 0.0), abs=1e-4
        )
    slid = T_obj.copy()
    slid[:3, 3] += [0.0, 0.0, 0.05]
    assert offset(slid) == pytest.approx((0.05, 0.0), abs=1e-6)
    # the same turn about the object's own origin moves the grip on the object by
    # 2 sin(15 deg) x 15 cm
    slip, _ = offset(about(T_tcp[:3, 1], 30, T_obj[:3, 3]) @ T_obj)
    assert slip == pytest.approx(2 * math.sin(math.radians(15)) * 0.1513, rel=0.02)
    # tilted off the grip axis (about the TCP's x)
    assert offset(about(T_tcp[:3, 0], 25, T_tcp[:3, 3]) @ T_obj)[1] == pytest.approx(25.0)


def _turned_on_the_table(yaw_search: bool) -> float:
    """The iron turned 35 degrees on the table between two frames, then still: its
    rotation error (degrees) two frames later."""
    from pogs_bt.perception.tracking.tracker import TrackerConfig

    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="iron_shelf"), seed=0)
    model = oracle_model(world)
    truth = sim_truth_fn(model, world)
    tracker = Tracker(model, TrackerConfig(yaw_search=yaw_search))
    tracker.start(_frame(clock, world, tracker))
    tracker.step(_frame(clock, world, tracker))
    iron = world.object("clothes iron")
    T = iron.T_world_obj
    iron.T_world_obj = yaw_pose(T[0, 3], T[1, 3], T[2, 3], yaw_of(T) + math.radians(35.0))
    for _ in range(2):
        tracker.step(_frame(clock, world, tracker))
    return math.degrees(
        pose_error(tracker.track("clothes_iron").T_world_obj, truth()["clothes_iron"])[1]
    )


def test_an_object_turned_quickly_on_the_table_is_found_by_the_yaw_search():
    """The optimiser alone follows a quick turn over several frames (measured: 15 degrees
    off two frames on); the search about world up catches it on the second."""
    searched, plain = _turned_on_the_table(True), _turned_on_the_table(False)
    # measured 4.1 degrees with two torch threads, 9.0 with one (the refinement's sums in
    # another order land in another spot of a flat minimum); plain: 24.0 either way
    assert searched < 12.0, searched
    assert plain > searched + 10.0, (searched, plain)


def test_a_searched_object_must_rest_on_the_table_or_on_another_object(setup):
    """Where the search may put an object not held: on the table or on top of another
    tracked object (the iron on the shelf), never in the air (the arm's unexplained
    stereo points once drew the iron 33 cm up) nor sunk into the table."""
    _clock, _world, model = setup
    tracker = Tracker(model)
    g = next(k for k, t in enumerate(tracker.tracks) if t.name == "clothes_iron")
    h = next(k for k, t in enumerate(tracker.tracks) if t.name == "shelf")
    home = tracker.T0[g].copy()
    assert tracker.search.supported(g, home)
    for dz in (0.2, -0.05):
        moved = home.copy()
        moved[2, 3] += dz
        assert not tracker.search.supported(g, moved), dz
    shelf = tracker.tracks[h].T_world_obj
    shelf_top = float(np.percentile((tracker.shapes.points[h] @ shelf[:3, :3].T)[:, 2], 98))
    iron_bottom = float(np.percentile((tracker.shapes.points[g] @ home[:3, :3].T)[:, 2], 2))
    on_shelf = home.copy()
    on_shelf[:3, 3] = [shelf[0, 3], shelf[1, 3], shelf[2, 3] + shelf_top - iron_bottom]
    assert tracker.search.supported(g, on_shelf)


def test_a_still_object_keeps_its_pose_a_moved_one_is_followed():
    """The hold-still check on real renders: a fit that explains a still object worse
    (the optimiser stepped 3 cm and 12 degrees off, as a biased loss does a little each
    frame) is undone; the object a person moved fits its old pose worse, so its new
    pose stands."""
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="iron_shelf"), seed=0)
    model = oracle_model(world)
    tracker = Tracker(model)
    tracker.start(_frame(clock, world, tracker))
    tracker.step(_frame(clock, world, tracker))
    g_shelf = next(g for g, t in enumerate(tracker.tracks) if t.name == "shelf")
    g_iron = next(g for g, t in enumerate(tracker.tracks) if t.name == "clothes_iron")
    last = {g: tracker.tracks[g].T_world_obj.copy() for g in (g_shelf, g_iron)}

    iron = world.object("clothes iron")  # a person moves the iron 6 cm
    T = iron.T_world_obj
    iron.T_world_obj = yaw_pose(T[0, 3] + 0.06, T[1, 3], T[2, 3], yaw_of(T))
    obs = _frame(clock, world, tracker)
    poses = [t.T_world_obj.copy() for t in tracker.tracks]
    drifted = last[g_shelf].copy()
    drifted[:3, :3] = exp_so3(np.array([0, 0, math.radians(12)])) @ drifted[:3, :3]
    drifted[:3, 3] += [0.03, 0.0, 0.0]
    poses[g_shelf] = drifted
    poses[g_iron] = sim_truth_fn(model, world)()["clothes_iron"]
    held_poses = [t.T_world_obj for t in tracker.tracks]
    evidence, held = tracker.fit.assess_sets(obs, [poses, held_poses])
    # judged in one batch, each set as on its own
    for one, batched in (
        (tracker.fit.assess(obs, poses), evidence),
        (tracker.fit.assess(obs, held_poses), held),
    ):
        for a, b in zip(one, batched, strict=True):
            assert a == pytest.approx(b, abs=1e-6)
    before = tracker.holds
    tracker.hold_still(poses, evidence, held, [g_shelf, g_iron], held_poses)
    assert np.allclose(poses[g_shelf], last[g_shelf])  # undone
    assert np.linalg.norm(poses[g_iron][:3, 3] - last[g_iron][:3, 3]) > 0.05  # followed
    assert tracker.holds == before + 1


def test_an_object_carried_fast_is_followed_with_more_iterations_while_it_moves():
    """A person speeds the iron up to 8 cm and 8 degrees a frame (40 cm/s at 5 Hz): the
    frame's 8 iterations fall behind and lose it; with the catch-up (8 more on a frame
    after an object was seen moving) it is followed. Frames where nothing moved pay
    nothing."""
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="iron_shelf"), seed=0)
    model = oracle_model(world)
    truth = sim_truth_fn(model, world)
    iron = world.object("clothes iron")
    T0 = iron.T_world_obj.copy()
    frames, true = [], []

    def grab() -> None:
        clock.advance(0.2)
        frames.append(world.cameras["static"].read())
        true.append(truth()["clothes_iron"])

    for _ in range(3):
        grab()
    x = 0.0
    for v in (0.027, 0.053, 0.08, 0.08, 0.08):  # speeding up, then steady
        x += v
        yaw = yaw_of(T0) + math.radians(100 * x)
        iron.T_world_obj = yaw_pose(T0[0, 3] + x, T0[1, 3] - 0.3 * x, T0[2, 3], yaw)
        grab()

    def run(config: TrackerConfig) -> tuple[Tracker, list[float]]:
        tracker = Tracker(model, config)
        errors, catch_ups_at_rest = [], 0
        for k, f in enumerate(frames):
            obs = tracker.observe(f, f.depth)
            tracker.start(obs) if k == 0 else tracker.step(obs)
            errors.append(pose_error(tracker.track("clothes_iron").T_world_obj, true[k])[0])
            if k == 2:
                catch_ups_at_rest = tracker.catch_ups
        assert catch_ups_at_rest == 0  # nothing moved yet
        return tracker, errors

    caught, errors = run(TrackerConfig())
    assert max(errors) < 0.04, errors
    assert caught.track("clothes_iron").state != LOST
    assert caught.catch_ups >= 4  # every frame after the first that moved
    behind, errors_without = run(TrackerConfig(catch_up_iterations=0))
    assert behind.catch_ups == 0
    assert max(errors_without) > 0.08, errors_without  # the frame's 8 alone fall behind


def test_an_object_is_seen_moving_only_where_its_new_pose_clearly_fits_better(setup):
    """The catch-up's sign of motion: moved ``rest_motion`` or more and fitted
    ``catch_up_gain`` better than at the last pose. A fit wandering about a poorly
    explained object at rest moves it as far but gains a few hundredths."""
    _, _, model = setup
    tracker = Tracker(model)
    c = tracker.cfg
    last = [t.T_world_obj.copy() for t in tracker.tracks]
    poses = [T.copy() for T in last]
    for g, dx in enumerate((0.02, 0.02, 0.5 * c.rest_motion)):
        poses[g][0, 3] += dx
    held = [{"confidence": 0.6} for _ in poses]
    gains = (c.catch_up_gain + 0.03, c.catch_up_gain - 0.03, 0.3)
    evidence = [{"confidence": 0.6 + gain} for gain in gains]
    # moved 2 cm and clearly better: moving; 2 cm, barely better: wandering; 0.5 cm: at rest
    assert tracker.seen_moving(poses, evidence, held, [0, 1, 2], last) == {0}
    assert tracker.seen_moving(poses, evidence, held, [1, 2], last) == set()


def test_a_search_result_is_checked_turned_half_round(monkeypatch):
    """When the cheap score ranks only the wrong-way-round yaws first (seen on a trained
    iron: found 180 degrees off, then grasped, placed and regrasped that way), the best
    refined hypothesis turned half round competes and wins on confidence."""
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="iron_shelf"), seed=0)
    model = oracle_model(world)
    truth = sim_truth_fn(model, world)
    tracker = Tracker(model)
    tracker.start(_frame(clock, world, tracker))
    iron = world.object("clothes iron")
    T = iron.T_world_obj
    iron.T_world_obj = yaw_pose(T[0, 3] - 0.05, T[1, 3] + 0.08, T[2, 3], yaw_of(T) + 1.2)
    obs = _frame(clock, world, tracker)
    true_yaw = yaw_of(truth()["clothes_iron"])
    real_score = tracker.fit.score

    def wrong_way_first(obs_, g, T_):
        s = real_score(obs_, g, T_)
        off = abs(math.remainder(yaw_of(T_) - true_yaw, 2 * math.pi))
        return s + (10.0 if off > math.radians(120) else 0.0)

    monkeypatch.setattr(tracker.fit, "score", wrong_way_first)
    tr = tracker.track("clothes_iron")
    tr.state = LOST
    assert tracker.relocalize(obs, ["clothes_iron"]) == {"clothes_iron": True}
    dt, dr = pose_error(tr.T_world_obj, truth()["clothes_iron"])
    assert math.degrees(dr) < 15 and dt < 0.03, (dt, math.degrees(dr))


def test_a_refuted_pose_leaves_the_place_open_at_other_yaws(setup):
    """A grasp refutes the pose it was planned on: the same place 20 degrees turned (the
    object there, the estimate off) may still be found; the refuted pose may not."""
    _clock, _world, model = setup
    tracker = Tracker(model)
    tr = tracker.track("clothes_iron")
    T = tr.T_world_obj.copy()
    tracker.refute("clothes_iron", T, 0.0)
    turned = T.copy()
    turned[:3, :3] = exp_so3(np.array([0.0, 0.0, math.radians(20)])) @ T[:3, :3]
    nudged = T.copy()
    nudged[:3, 3] += [0.02, 0.0, 0.0]
    assert tracker.refutations.refutes(tr.name, nudged, 1.0)
    assert not tracker.refutations.refutes(tr.name, turned, 1.0)
    assert not tracker.refutations.refutes(tr.name, nudged, tracker.cfg.refuted_for_s + 1.0)
    tracker.refute("clothes_iron", T[:3, 3], 2.0)  # a place: every yaw there
    assert tracker.refutations.refutes(tr.name, turned, 3.0)
    # a pose seen close up (the wrist look) is refuted narrowly: 2 cm beside it stays open
    narrow = Tracker(model)
    narrow.refute("clothes_iron", T, 0.0, radius=0.012, yaw_deg=3.0)
    tr2 = narrow.track("clothes_iron")
    assert narrow.refutations.refutes(tr2.name, T, 1.0)
    assert not narrow.refutations.refutes(tr2.name, nudged, 1.0)


def test_a_hypothesis_off_its_objects_centre_is_scored_at_its_best_shift(setup):
    """A cluster's centre is not the object's (part of it claimed by its old estimate):
    the right yaw 5 cm off must be scored where it fits, and win over the same yaw
    unshifted (a trained shoe's true yaw, unshifted, ranked below 40 others)."""
    clock, world, model = setup
    truth = sim_truth_fn(model, world)
    tracker = Tracker(model)
    obs = _frame(clock, world, tracker)
    tracker.start(obs)
    g = [t.name for t in tracker.tracks].index("clothes_iron")
    T_true = truth()["clothes_iron"]
    off = T_true.copy()
    off[:2, 3] += [0.04, -0.03]
    score, shifted = tracker.fit.best_shift(obs, g, off)
    assert score > tracker.fit.score(obs, g, off)
    assert np.linalg.norm(shifted[:2, 3] - T_true[:2, 3]) < 0.02
    assert np.allclose(shifted[:3, :3], off[:3, :3]) and shifted[2, 3] == off[2, 3]


def test_refined_hypotheses_are_distinct_places_or_yaws():
    T = np.eye(4)
    near = T.copy()
    near[0, 3] = 0.01
    turned = T.copy()
    turned[:3, :3] = exp_so3(np.array([0.0, 0.0, math.radians(45)]))
    far = T.copy()
    far[1, 3] = 0.2
    chosen = ObjectSearch.distinct([(0.9, T), (0.8, near), (0.7, turned), (0.6, far)], 3)
    assert [c is T or c is turned or c is far for c in chosen] == [True, True, True]
    assert len(chosen) == 3 and chosen[1] is turned


def test_an_object_standing_inside_another_is_not_in_its_place():
    """A shoe put in a shoe rack stands on the rack's floor inside its walls: not two
    objects in one place. The shoe's estimate on the rack's points at table height is."""
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="shoe_rack"), seed=0)
    model = oracle_model(world)
    tracker = Tracker(model)
    names = [t.name for t in tracker.tracks]
    g, h = names.index("shoe"), names.index("shoe_rack")
    rack = tracker.T0[h]
    on_table = tracker.T0[g].copy()
    on_table[:2, 3] = rack[:2, 3]  # the shoe's height on the table, at the rack's place
    assert tracker.relations.overlap(g, on_table, h, rack)
    inside = on_table.copy()
    inside[2, 3] += 0.01  # on the rack's 1 cm floor
    assert not tracker.relations.overlap(g, inside, h, rack)


def test_an_object_the_robot_put_in_another_shares_its_place_until_either_moves():
    """Told by the place behaviour: the shoe is in the rack. Even tracked tilted (its
    bottom below the rack's floor, which the geometry alone calls one place), the two
    are not 'one place' until one of them moves away."""
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="shoe_rack"), seed=0)
    model = oracle_model(world)
    tracker = Tracker(model)
    names = [t.name for t in tracker.tracks]
    g, h = names.index("shoe"), names.index("shoe_rack")
    rack = tracker.T0[h]
    in_rack = tracker.T0[g].copy()
    in_rack[:2, 3] = rack[:2, 3]
    assert tracker.relations.overlap(g, in_rack, h, rack)
    tracker.rests_on("shoe", "shoe_rack", in_rack)
    assert not tracker.relations.overlap(g, in_rack, h, rack)
    assert not tracker.relations.overlap(h, rack, g, in_rack)
    nudged = in_rack.copy()
    nudged[0, 3] += 0.02  # still in the rack
    assert not tracker.relations.overlap(g, nudged, h, rack)
    moved_rack = rack.copy()
    moved_rack[0, 3] += 0.3  # the person took the rack away: a fresh question
    back = in_rack.copy()
    assert tracker.relations.overlap(g, back, h, rack) is False
    assert tracker.relations.overlap(g, moved_rack @ np.linalg.inv(rack) @ back, h, moved_rack)


def test_an_object_at_rest_stands_as_scanned_one_moving_keeps_its_tilt(setup):
    """A fit tilted 12 degrees on a still object is the optimiser's: put back upright
    about the object's centre, yaw kept. The same tilt on an object moving 3 cm in the
    frame (carried tilted) is kept."""
    _clock, _world, model = setup
    tracker = Tracker(model)
    g = [t.name for t in tracker.tracks].index("clothes_iron")
    T0 = tracker.T0[g]
    yawed = T0.copy()
    yawed[:3, :3] = exp_so3(np.array([0.0, 0.0, 0.4])) @ T0[:3, :3]
    tilted = yawed.copy()
    tilted[:3, :3] = exp_so3(np.array([math.radians(12), 0.0, 0.0])) @ yawed[:3, :3]
    settled = tracker.settled(g, tilted, tilted)
    assert math.degrees(pose_error(settled, yawed)[1]) < 1.0  # upright, same yaw
    centre = tracker.shapes.middle[g]
    assert np.allclose(
        settled[:3, :3] @ centre + settled[:3, 3], tilted[:3, :3] @ centre + tilted[:3, 3]
    )
    before = tilted.copy()
    before[0, 3] -= 0.03
    assert np.allclose(tracker.settled(g, tilted, before), tilted)  # moving: as fitted
    fallen = yawed.copy()
    fallen[:3, :3] = exp_so3(np.array([math.radians(60), 0.0, 0.0])) @ yawed[:3, :3]
    assert np.allclose(tracker.settled(g, fallen, fallen), fallen)  # on its side: as fitted


def test_an_object_refined_standing_turns_about_up_and_keeps_its_tilt(setup):
    """``_optimise(..., standing=(g,))``: the close look's stood-up candidates are fitted
    turning about the scanned up axis alone (refined freely, a half-turned iron stood up
    tilted 16 degrees again, run i25t2 replayed); the fit still moves and turns it."""
    clock, world, model = setup
    tracker = Tracker(model)
    tracker.start(_frame(clock, world, tracker))
    g = [t.name for t in tracker.tracks].index("clothes_iron")
    truth = sim_truth_fn(model, world)()["clothes_iron"]
    start = truth.copy()
    start[:3, :3] = exp_so3(np.array([0.0, 0.0, math.radians(12)])) @ truth[:3, :3]
    start[:2, 3] += [0.015, -0.01]
    poses = [t.T_world_obj.copy() for t in tracker.tracks]
    poses[g] = start
    obs = _frame(clock, world, tracker)
    out, _ = tracker.fit.optimise(obs, poses, [g], 30, standing=(g,))
    up0, up = start[:3, :3] @ np.array([0, 0, 1.0]), out[g][:3, :3] @ np.array([0, 0, 1.0])
    assert float(up0 @ up) > math.cos(math.radians(0.01))  # the tilt is kept
    yaw_moved = abs(math.degrees(yaw_of(out[g]) - yaw_of(start)))
    assert yaw_moved > 2.0 or pose_error(out[g], start)[0] > 0.005  # and it was fitted
    assert pose_error(out[g], truth)[0] < pose_error(start, truth)[0]


@pytest.mark.parametrize("standing", [True, False])
def test_a_close_look_refines_an_object_at_rest_standing(standing):
    """The close look (refine) stands an estimate tilted within ``upright_snap_deg`` as
    it was scanned and fits it turning about up alone, as tracking at rest does: refined
    freely from the wrist camera, a trained shoe came out 4-11 degrees tilted (replayed
    looks of runs s35, s31b). Off (``refine_standing=False``) the tilt is fitted."""
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="shoe_rack"), seed=0)
    model = oracle_model(world)
    tracker = Tracker(model, TrackerConfig(refine_standing=standing, refine_half_turn=False))
    tracker.start(_frame(clock, world, tracker))
    truth = sim_truth_fn(model, world)()["shoe"]
    g = [t.name for t in tracker.tracks].index("shoe")
    tr = tracker.tracks[g]
    centre = tracker.shapes.centre(g, truth)
    tilt = np.eye(4)
    tilt[:3, :3] = exp_so3(np.array([math.radians(10.0), 0.0, math.radians(6.0)]))
    tilt[:3, 3] = centre - tilt[:3, :3] @ centre + [0.01, -0.008, 0.0]
    tr.T_world_obj = tr.T_prev = tilt @ truth
    found = tracker.refine(_wrist_look_at(world, tracker, "shoe"), ["shoe"])
    assert found["shoe"]
    T = tr.T_world_obj
    tilt_left = math.degrees(math.acos(min(1.0, float(T[:3, 2] @ truth[:3, 2]))))
    if standing:
        assert tilt_left < 0.1, tilt_left
        dt, dr = pose_error(T, truth)
        assert dt < 0.01 and math.degrees(dr) < 4, (dt, math.degrees(dr))
    else:
        assert tilt_left > 0.5, tilt_left


def test_an_object_picked_up_again_no_longer_rests_where_it_was_put():
    """Once the shoe is in the hand again (hinted), its old place in the rack is no
    longer its own: a search must not put it back there on the rest memory (seen: a
    look-alike on the rack's slats accepted 50 cm from the shoe)."""
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="shoe_rack"), seed=0)
    model = oracle_model(world)
    tracker = Tracker(model)
    tracker.start(_frame(clock, world, tracker))
    names = [t.name for t in tracker.tracks]
    g, h = names.index("shoe"), names.index("shoe_rack")
    rack = tracker.T0[h]
    in_rack = tracker.T0[g].copy()
    in_rack[:2, 3] = rack[:2, 3]
    tracker.rests_on("shoe", "shoe_rack", in_rack)
    assert not tracker.relations.overlap(g, in_rack, h, rack)
    shoe = tracker.tracks[g]
    # the put-down's own hint comes in the same step as the news: it still rests there
    tracker.step(_frame(clock, world, tracker), {"shoe": shoe.T_world_obj})
    assert not tracker.relations.overlap(g, in_rack, h, rack)
    tracker.step(_frame(clock, world, tracker), {"shoe": shoe.T_world_obj})  # in the hand
    assert tracker.relations.overlap(g, in_rack, h, rack)


def test_a_contested_estimate_is_defended_at_its_best(setup):
    """Iron run i4: a person turned the iron, its estimate kept the place but not the turn
    (130 degrees off); the lost jigsaw's search refined a jigsaw onto the iron's points and
    displaced it. A contest is against the object turned and refined at its place."""
    clock, world, model = setup
    tracker = Tracker(model)
    truth = sim_truth_fn(model, world)
    tracker.start(_frame(clock, world, tracker))
    obs = _frame(clock, world, tracker)
    names = [t.name for t in tracker.tracks]
    g_iron, g_jig = names.index("clothes_iron"), names.index("jigsaw")
    iron, jigsaw = tracker.tracks[g_iron], tracker.tracks[g_jig]
    T_iron = truth()["clothes_iron"]
    turn = np.eye(4)
    turn[:3, :3] = exp_so3(np.array([0.0, 0.0, math.radians(130)]))
    turn[:3, 3] = T_iron[:3, 3] - turn[:3, :3] @ T_iron[:3, 3]
    iron.T_world_obj = iron.T_prev = turn @ T_iron
    jigsaw.state = LOST
    poses = [t.T_world_obj for t in tracker.tracks]
    as_estimated = tracker.fit.assess(obs, poses)[g_iron]["confidence"]
    poses[g_iron] = T_iron
    at_truth = tracker.fit.assess(obs, poses)[g_iron]["confidence"]
    hyp = jigsaw.T_world_obj.copy()
    hyp[:2, 3] = T_iron[:2, 3]
    hyp[:3, :3] = exp_so3(np.array([0.0, 0.0, math.radians(270)])) @ hyp[:3, :3]
    defended = tracker.search.defend(obs, g_jig, g_iron, hyp, {})["confidence"]
    assert defended >= max(at_truth - 0.03, as_estimated + 0.15)
    # its estimate 8 cm off as well (run i7): defended at the contested place
    off = iron.T_world_obj.copy()
    off[:2, 3] += [0.08, 0.0]
    iron.T_world_obj = iron.T_prev = off
    assert tracker.search.defend(obs, g_jig, g_iron, hyp, {})["confidence"] >= at_truth - 0.03
    iron.T_world_obj = iron.T_prev = turn @ T_iron

    def contest(T_hyp):
        best = {"conf": -1.0, "rank": -math.inf, "T": None, "ev": None, "displaced": []}
        tracker.search.consider(obs, g_jig, T_hyp, [g_iron], False, best)
        return best

    assert contest(hyp)["T"] is None  # the iron keeps its place
    # against the estimate as it stood, the jigsaw would have won it (what i4 did)
    tracker.search.defend = lambda obs, g, h, at, best: {  # no feature gain: the full margin
        "confidence": as_estimated,
        "features": math.inf,
    }
    assert contest(hyp)["displaced"] == [g_iron]


def test_a_weak_estimate_keeps_no_search_off_its_points_and_is_contested_nearby():
    """Shoe run s19: the jigsaw's estimate stayed where a person had put the shoe,
    explaining the shoe at 0.52-0.58 (reference 0.76) and still `tracking`; the shoe's
    search left those points out and never tried the shoe there."""
    clock = SimClock()  # a world of its own: the shared one has objects moved by others
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="iron_shelf"), seed=0)
    model = oracle_model(world)
    tracker = Tracker(model)
    truth = sim_truth_fn(model, world)
    tracker.start(_frame(clock, world, tracker))
    obs = _frame(clock, world, tracker)
    names = [t.name for t in tracker.tracks]
    g_iron = names.index("clothes_iron")
    iron, jigsaw = tracker.track("clothes_iron"), tracker.track("jigsaw")
    T_iron = truth()["clothes_iron"]
    on_iron = T_iron.copy()
    on_iron[2, 3] = jigsaw.T_world_obj[2, 3]
    jigsaw.T_world_obj = jigsaw.T_prev = on_iron
    iron.T_world_obj = iron.T_prev = iron.T_world_obj.copy()
    iron.T_world_obj[:2, 3] += [0.0, 0.35]  # its estimate far off: only a cluster finds it
    iron.state = LOST

    def near_iron(cands):
        return any(np.linalg.norm(c[:2] - T_iron[:2, 3]) < 0.05 for c in cands)

    jigsaw.state, jigsaw.reference, jigsaw.confidence = TRACKING, 0.76, 0.74
    assert tracker.search.claims(jigsaw)
    assert not near_iron(tracker.search.candidates(obs, g_iron))  # explained: not searched
    jigsaw.confidence = 0.55
    assert not tracker.search.claims(jigsaw)
    assert near_iron(tracker.search.candidates(obs, g_iron))
    # a hypothesis near a weak estimate contests it, though their cores do not overlap
    # (run i7: the iron's estimate 7 cm off its points)
    g_jig = names.index("jigsaw")
    beside = on_iron.copy()
    beside[:2, 3] += [0.07, 0.0]
    assert not tracker.relations.overlap(g_iron, T_iron, g_jig, beside)
    jigsaw.T_world_obj = jigsaw.T_prev = beside
    assert tracker.search.contested(g_iron, T_iron, g_jig, beside)
    jigsaw.confidence = 0.74
    assert not tracker.search.contested(g_iron, T_iron, g_jig, beside)
    tracker.cfg.claim_of_reference = 0.0  # off: every tracking estimate claims
    jigsaw.confidence = 0.1
    assert tracker.search.claims(jigsaw)


def test_a_refuted_object_is_searched_for_under_a_confident_estimate():
    """Iron run i10: the jigsaw's search had taken the iron's new place (0.70, claiming
    it), the iron's estimate sat on the jigsaw; three wrist looks did not see the iron
    there, and each search after them found the jigsaw's place again. Refuted, an
    object is looked for on claimed points too, for ``refuted_for_s``. (Who then wins
    the place is the contest's: with the true meshes a jigsaw explains the iron's points
    as well as the iron does, so here only the candidates are checked; bench/replay.py
    runs/i10 ... --refuted shows the trained model's iron winning.)"""
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="iron_shelf"), seed=0)
    model = oracle_model(world)
    tracker = Tracker(model)
    truth = sim_truth_fn(model, world)
    tracker.start(_frame(clock, world, tracker))
    obs = _frame(clock, world, tracker)
    g = [t.name for t in tracker.tracks].index("clothes_iron")
    iron, jigsaw = tracker.track("clothes_iron"), tracker.track("jigsaw")
    T_iron = truth()["clothes_iron"]
    on_iron = T_iron.copy()
    on_iron[2, 3] = jigsaw.T_world_obj[2, 3]
    jigsaw.T_world_obj = jigsaw.T_prev = on_iron
    jigsaw.state, jigsaw.confidence = TRACKING, jigsaw.reference  # a confident claim
    wrong = iron.T_world_obj.copy()
    wrong[:2, 3] += [0.0, 0.35]
    iron.T_world_obj = iron.T_prev = wrong

    def near_iron(cands):
        return any(np.linalg.norm(c[:2] - T_iron[:2, 3]) < 0.05 for c in cands)

    assert tracker.search.claims(jigsaw)
    assert not near_iron(tracker.search.candidates(obs, g))  # explained: not searched
    tracker.refute("clothes_iron", wrong, obs.t)
    assert iron.state == LOST and tracker.refutations.doubted(iron.name, obs.t)
    assert near_iron(tracker.search.candidates(obs, g))
    later = tracker.cfg.refuted_for_s + 1.0
    obs.t += later  # the doubt has expired
    assert not near_iron(tracker.search.candidates(obs, g))
    obs.t -= later
    tracker.cfg.search_claimed_when_refuted = False
    assert not near_iron(tracker.search.candidates(obs, g))


def test_better_appearance_lowers_the_contest_margin_never_below_zero():
    """Look-alikes fill each other's depth nearly alike: a challenger that also explains
    the features better needs less than the full margin (run i10: the iron at 0.78 and
    features 0.29 against the jigsaw's 0.70 and 0.13), never less than to be ahead."""
    clock = SimClock()
    world = SimWorld(RobotSettings(), clock, SimSettings(scene="iron_shelf"), seed=0)
    tracker = Tracker(oracle_model(world))
    c = tracker.cfg
    iron = {"confidence": 0.78, "features": 0.29}
    jigsaw = {"confidence": 0.70, "features": 0.13}
    margin = tracker.search.contest_margin(iron, jigsaw)
    assert margin == pytest.approx(c.relocalize_margin - c.contest_feature_weight * 0.16)
    assert iron["confidence"] >= jigsaw["confidence"] + margin
    assert tracker.search.contest_margin(jigsaw, iron) == c.relocalize_margin  # worse: full margin
    assert tracker.search.contest_margin({"features": 5.0}, jigsaw) == 0.0


def test_gaussians_follow_each_objects_pose_update(setup):
    """The host-side object motion and the device-side placement of the Gaussians put each
    one where its object's pose, updated by exp(w, v) in the object's frame, takes it."""
    from pogs_bt.geometry import exp_so3
    from pogs_bt.perception.splat.raster_torch import quat_to_rotmat
    from pogs_bt.perception.tracking.pose_update import object_motion

    _, _, model = setup
    tracker = Tracker(model)
    rng = np.random.default_rng(0)
    poses = [
        t.T_world_obj @ yaw_pose(*rng.uniform(-0.1, 0.1, 3), rng.uniform(-1, 1))
        for t in tracker.tracks
    ]
    w = rng.uniform(-0.3, 0.3, (tracker.G, 3))
    v = rng.uniform(-0.05, 0.05, (tracker.G, 3))
    motion = object_motion(tracker.fit._pose_frame(poses), w, v)
    means, quats = tracker.fit._gaussians_eager(*tracker.fit._placement(motion))
    local = tracker.fit.local.numpy()
    for g, P in enumerate(poses):
        D = np.eye(4)
        D[:3, :3], D[:3, 3] = exp_so3(w[g]), v[g]
        X = P @ D @ np.linalg.inv(tracker.T0[g])  # scan -> now
        ours = local == g
        want = tracker.fit.means0[ours].double().numpy() @ X[:3, :3].T + X[:3, 3]
        np.testing.assert_allclose(means[ours].double().numpy(), want, atol=2e-5)
        R_now = quat_to_rotmat(quats[ours].double())
        R_scan = quat_to_rotmat(tracker.fit.quats0[ours].double())
        np.testing.assert_allclose(R_now.numpy(), X[:3, :3] @ R_scan.numpy(), atol=2e-5)


def test_the_devices_gradient_reaches_each_objects_pose_update(setup):
    """The chain from the Gaussians back to each object's (w, v): the device's gradient in
    the placement tensors, unpacked (_placement_grad) and carried through the host's pose
    math, equals finite differences of the same function (float64 throughout)."""
    from pogs_bt.perception.tracking.pose_update import object_motion

    _, _, model = setup
    tracker = Tracker(model)
    tracker.fit.means0 = tracker.fit.means0.double()  # the placement's dtype
    tracker.fit._place_means = tracker.fit._place_means.double()
    tracker.fit._place_quats = tracker.fit._place_quats.double()
    rng = np.random.default_rng(4)
    poses = [t.T_world_obj @ yaw_pose(0.02, -0.01, 0.0, 0.3) for t in tracker.tracks]
    frame = tracker.fit._pose_frame(poses)
    N = len(tracker.fit.idx)
    A_m, A_q = rng.normal(size=(N, 3)), rng.normal(size=(N, 4))

    def f(x: np.ndarray) -> float:
        means, quats = tracker.fit._gaussians_eager(
            *tracker.fit._placement(object_motion(frame, x[:, :3], x[:, 3:]))
        )
        return float((means.numpy() * A_m).sum() + (quats.numpy() * A_q).sum())

    x = rng.normal(size=(tracker.G, 6)) * 0.1
    motion = object_motion(frame, x[:, :3], x[:, 3:])
    placement = tracker.fit._placement(motion, grad=True)
    means, quats = tracker.fit._gaussians_eager(*placement)
    ((means * torch.from_numpy(A_m)).sum() + (quats * torch.from_numpy(A_q)).sum()).backward()
    grad = motion.backward(*tracker.fit._placement_grad(placement))
    numeric = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        up, down = x.copy(), x.copy()
        up[i] += 1e-6
        down[i] -= 1e-6
        numeric[i] = (f(up) - f(down)) / 2e-6
    np.testing.assert_allclose(grad, numeric, rtol=1e-6, atol=1e-5)
    assert np.abs(grad).min() > 1e-3  # every object, every coordinate pulls

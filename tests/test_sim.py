"""The simulated world: rendering is right, stereo is close, physics is honest, runs repeat."""

from __future__ import annotations

import math

import numpy as np
import pytest

from pogs_bt.clock import SimClock
from pogs_bt.geometry import yaw_pose
from pogs_bt.jobs import JobState
from pogs_bt.motion.config import RobotSettings
from pogs_bt.perception.cameras import Intrinsics, look_at
from pogs_bt.perception.stereo import SGBMStereo
from pogs_bt.sim.meshes import BUILTIN_ASSETS, box
from pogs_bt.sim.render import TABLE_ID, Geometry, Renderer
from pogs_bt.sim.scene import builtin_scene_names
from pogs_bt.sim.world import SimSettings, SimWorld


def make_world(scene="iron_shelf", seed=0, **kw):
    return SimWorld(RobotSettings(), SimClock(), SimSettings(scene=scene, **kw), seed)


def test_rendered_depth_of_a_box_equals_the_analytic_depth():
    g = Geometry()
    v, f = box((0.2, 0.2, 0.1), (0.0, 0.0, 0.05))
    g.add(v, f, 5)
    K = Intrinsics.from_fov(160, 120, 60.0)
    T = look_at(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.0]), up=np.array([0, 1.0, 0]))
    out = Renderer().render(g, K, T)
    centre = out.depth[50:70, 70:90]
    assert np.allclose(centre, 0.9, atol=1e-5)  # camera at 1 m, box top at 0.1 m
    assert (out.instance[50:70, 70:90] == 5).all()
    # a pixel far outside the box sees nothing
    assert out.depth[0, 0] == 0 and out.instance[0, 0] == -1
    # every box pixel's back-projection lies on the box top plane
    ys, xs = np.nonzero(out.instance == 5)
    z = out.depth[ys, xs]
    X = (xs - K.cx) / K.fx * z
    assert np.all(np.abs(X) <= 0.1 + 2 * z / K.fx)


def test_stereo_depth_on_a_textured_plane_is_within_a_few_percent():
    world = make_world("drill_servo", show_robot=False, image_noise=1.0)
    frame = world.cameras["static"].read()
    true = frame.extras["true_depth"]
    table = (frame.extras["instance"] == TABLE_ID) & (true > 0)
    est = frame.depth
    both = table & (est > 0)
    assert both.sum() > 0.6 * table.sum()
    rel = np.abs(est[both] - true[both]) / true[both]
    assert np.median(rel) < 0.01 and np.percentile(rel, 90) < 0.03


def test_instance_ids_match_the_objects_they_show():
    world = make_world("jigsaw_shelf", depth="none")
    frame = world.cameras["static"].read()
    inst, depth = frame.extras["instance"], frame.extras["true_depth"]
    K, T = frame.intrinsics, frame.T_world_camera
    assert set(frame.extras["labels"]) <= set(np.unique(inst))
    for obj in world.objects:
        ys, xs = np.nonzero(inst == obj.instance_id)
        z = depth[ys, xs]
        cam = np.stack([(xs - K.cx) / K.fx * z, (ys - K.cy) / K.fy * z, z], axis=1)
        world_pts = cam @ T[:3, :3].T + T[:3, 3]
        local = (world_pts - obj.T_world_obj[:3, 3]) @ obj.T_world_obj[:3, :3]
        lo, hi = obj.mesh.bounds
        inside = np.all((local >= lo - 0.003) & (local <= hi + 0.003), axis=1)
        assert inside.mean() > 0.99, obj.label


def _grasp_pose(world, label, local_point, closing_axis_local=(0.0, 1.0, 0.0)):
    """TCP pose: approach straight down, fingers closing along an axis of the object."""
    obj = world.object(label)
    T_obj = obj.T_world_obj
    p = T_obj[:3, :3] @ np.asarray(local_point) + T_obj[:3, 3]
    y = T_obj[:3, :3] @ np.asarray(closing_axis_local)
    z = np.array([0.0, 0.0, -1.0])
    x = np.cross(y, z)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y, z, p
    return T


def _run(world, job):
    job.start()
    for _ in range(5000):
        world.clock.advance(0.01)
        state = job.poll_at(world.clock.now()) if hasattr(job, "poll_at") else job.poll()
        if state.done:
            return state
    raise AssertionError("job never finished")


def _move(world, T, linear=False):
    robot = world.robot
    planner = robot.planner
    traj = planner.linear_move(robot.q, T) if linear else planner.pose_move(robot.q, T)
    assert _run(world, robot.execute(traj)) is JobState.SUCCEEDED


def test_sim_arm_picks_the_iron_given_a_correct_grasp_pose_by_hand():
    world = make_world("iron_shelf", depth="none")
    grasp = _grasp_pose(world, "clothes iron", (0.02, 0.0, 0.135))
    pre = grasp.copy()
    pre[2, 3] += 0.12
    assert _run(world, world.gripper.open()) is JobState.SUCCEEDED
    _move(world, pre)
    _move(world, grasp, linear=True)
    assert _run(world, world.gripper.close()) is JobState.SUCCEEDED
    assert world.gripper.object_detected() and world.truth.held() == "clothes iron"
    assert 0.025 < world.gripper.width() < 0.04  # the 32 mm handle
    z0 = world.object("clothes iron").T_world_obj[2, 3]
    lift = grasp.copy()
    lift[2, 3] += 0.15
    _move(world, lift, linear=True)
    assert world.object("clothes iron").T_world_obj[2, 3] == pytest.approx(z0 + 0.15, abs=1e-4)


def test_a_miss_holds_nothing():
    world = make_world("iron_shelf", depth="none")
    grasp = _grasp_pose(world, "clothes iron", (0.02, 0.0, 0.135))
    grasp[:3, 3] += [0.0, 0.0, 0.10]  # 10 cm above the handle
    _move(world, grasp)
    assert _run(world, world.gripper.close()) is JobState.SUCCEEDED
    assert not world.gripper.object_detected() and world.truth.held() is None
    assert world.gripper.width() == 0.0


@pytest.mark.parametrize("friction,holds", [(0.5, False), (50.0, True)])
def test_grasp_outside_the_friction_cone_does_not_hold(friction, holds):
    world = make_world("iron_shelf", depth="none", friction=friction)
    # close along the handle's length: the fingers meet the handle's sloping ends, whose
    # normals are far from the closing axis; only an absurd friction would hold that
    grasp = _grasp_pose(
        world, "clothes iron", (0.02, 0.0, 0.15), closing_axis_local=(1.0, 0.0, 0.0)
    )
    _move(world, grasp)
    _run(world, world.gripper.close())
    assert (world.truth.held() == "clothes iron") is holds


def test_released_objects_settle_on_the_surface_below():
    world = make_world("shoe_rack", depth="none")
    shoe = world.object("shoe")
    rack = world.object("shoe rack")
    # hold the shoe over the rack (as if carried), then release
    world.held = shoe
    world.T_tcp_held = np.linalg.inv(world.tcp_pose()) @ yaw_pose(
        rack.T_world_obj[0, 3], rack.T_world_obj[1, 3], 0.30, 0.3
    )
    world.clock.advance(0.01)
    world._on_open()
    assert shoe.T_world_obj[2, 3] == pytest.approx(0.01, abs=1e-6)  # on the rack's 1 cm floor
    assert math.atan2(shoe.T_world_obj[1, 0], shoe.T_world_obj[0, 0]) == pytest.approx(0.3)
    world2 = make_world("jigsaw_shelf", depth="none")
    jig, shelf = world2.object("jigsaw"), world2.object("shelf")
    world2.held = jig
    world2.T_tcp_held = np.linalg.inv(world2.tcp_pose()) @ yaw_pose(
        shelf.T_world_obj[0, 3], shelf.T_world_obj[1, 3], 0.4, 0.0
    )
    world2.clock.advance(0.01)
    world2._on_open()
    assert jig.T_world_obj[2, 3] == pytest.approx(0.12, abs=1e-6)  # on the shelf top
    # and on the table, nothing ever sinks below it
    for obj in world2.objects:
        assert obj.world_vertices()[:, 2].min() >= world2.table_z - 1e-9


@pytest.mark.parametrize("tier", [1, 2])
def test_the_human_moves_objects_continuously_on_the_table_and_in_view(tier):
    world = make_world("jigsaw_shelf", depth="none", seed=3)
    before = {o.label: o.T_world_obj.copy() for o in world.objects}
    end = world.perturb(tier)
    path = []
    while world.clock.now() < end + 0.1:
        world.clock.advance(0.05)
        path.append(world.object("jigsaw").T_world_obj[:3, 3].copy())
    steps = np.linalg.norm(np.diff(np.array(path), axis=0), axis=1)
    assert steps.max() < 0.05  # at most 1 m/s between 50 ms samples: no teleport
    assert end - 0.0 > 1.5
    x0, y0, x1, y1 = world.table_bounds
    cam = world.cameras["static"]
    for obj in world.objects:
        p = obj.T_world_obj[:3, 3]
        assert x0 <= p[0] <= x1 and y0 <= p[1] <= y1
        assert cam.sees(p, 0.0)
        assert obj.world_vertices()[:, 2].min() == pytest.approx(world.table_z, abs=1e-6)
        if not obj.movable:
            assert np.allclose(obj.T_world_obj, before[obj.label])
    yaw_changes = [
        abs(
            (
                math.atan2(o.T_world_obj[1, 0], o.T_world_obj[0, 0])
                - math.atan2(before[o.label][1, 0], before[o.label][0, 0])
                + math.pi
            )
            % (2 * math.pi)
            - math.pi
        )
        for o in world.objects
        if o.movable
    ]
    if tier == 1:
        assert max(yaw_changes) <= math.pi / 2 + 1e-9


def test_the_human_turns_a_held_tool_in_the_gripper():
    world = make_world("drill_servo", depth="none")
    drill = world.object("drill")
    world.held = drill
    world.T_tcp_held = np.linalg.inv(world.tcp_pose()) @ drill.T_world_obj
    start = world.T_tcp_held.copy()
    end = world.human.turn_in_gripper(
        drill, start, math.radians(25), world.clock.now(), world.set_held_offset
    )
    world.clock.advance(end + 0.1)
    R = start[:3, :3].T @ world.T_tcp_held[:3, :3]
    angle = math.degrees(math.acos((np.trace(R) - 1) / 2))
    assert angle == pytest.approx(25.0, abs=1e-6)


def test_a_held_object_pushed_into_the_table_is_recorded():
    """The simulator does not stop a held object at the table, so it reports each time
    one went in (how deep, how long): a run that would have hit the table says so."""
    world = make_world("drill_servo", depth="none")
    drill = world.object("drill")
    world.held = drill
    on_table = np.linalg.inv(world.tcp_pose()) @ drill.T_world_obj  # resting: touching
    down = np.eye(4)
    down[2, 3] = -0.05
    T_tcp_world = np.linalg.inv(world.tcp_pose())
    for offset, seconds in ((on_table, 0.5), (T_tcp_world @ down @ drill.T_world_obj, 0.5)):
        world.set_held_offset(offset)
        world.clock.advance(seconds)
    world.set_held_offset(on_table)
    world.clock.advance(0.5)
    report = world.collision_report()
    assert report["held_object_in_table"] == 1
    assert report["max_depth_cm"] == pytest.approx(5.0, abs=0.6)
    assert 0.3 < report["seconds"] < 0.7


def test_same_seed_same_frames_and_another_seed_differs():
    a = make_world("iron_shelf", seed=5).cameras["static"].read()
    b = make_world("iron_shelf", seed=5).cameras["static"].read()
    c = make_world("iron_shelf", seed=6).cameras["static"].read()
    assert np.array_equal(a.left, b.left) and np.array_equal(a.depth, b.depth)
    assert not np.array_equal(a.left, c.left)


def test_frames_follow_the_sim_clock_not_the_machine():
    world = make_world("iron_shelf", depth="none")
    cam = world.cameras["static"]
    first = cam.read()
    assert cam.read() is first  # same frame period: the same frame
    world.clock.advance(1.0 / cam.fps)
    assert cam.read().t == pytest.approx(1.0 / cam.fps)


@pytest.mark.parametrize("scene", builtin_scene_names())
def test_every_builtin_scene_loads_renders_and_shows_its_objects(scene):
    world = make_world(scene, depth="none")
    frame = world.cameras["static"].read()
    ids = set(np.unique(frame.extras["instance"]))
    assert {o.instance_id for o in world.objects} <= ids
    wrist = world.cameras["wrist"].read()
    assert wrist.left.shape == (360, 640, 3)


def test_builtin_assets_are_closed_and_irregular():
    import trimesh

    for name, make in BUILTIN_ASSETS.items():
        m = make()
        parts = trimesh.Trimesh(m.vertices, m.faces, process=False).split(only_watertight=False)
        assert all(p.is_watertight for p in parts), name
        assert m.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-9), name
    assert len(BUILTIN_ASSETS["clothes_iron"]().faces) > 500  # not a box


def test_user_mesh_files_load_with_their_textures(tmp_path):
    import trimesh
    from PIL import Image

    from pogs_bt.sim.meshes import load_mesh_file

    mesh = trimesh.creation.icosphere(subdivisions=2, radius=0.05)
    uv = np.column_stack([mesh.vertices[:, 0] * 5 + 0.5, mesh.vertices[:, 1] * 5 + 0.5])
    image = Image.fromarray((np.random.default_rng(0).random((32, 32, 3)) * 255).astype(np.uint8))
    mesh.visual = trimesh.visual.TextureVisuals(uv=uv, image=image)
    path = tmp_path / "ball.obj"
    mesh.export(path)
    loaded = load_mesh_file(path)
    assert loaded.uv is not None and loaded.image is not None
    assert loaded.vertices[:, 2].min() == pytest.approx(0.0, abs=1e-6)


def test_sgbm_holes_are_zero_not_garbage():
    rng = np.random.default_rng(0)
    flat = np.full((120, 160, 3), 128, np.uint8)  # textureless: no match possible
    img = flat.copy()
    img[40:80, 60:100] = (rng.random((40, 40, 3)) * 255).astype(np.uint8)
    depth = SGBMStereo(num_disparities=32).depth(img, img, 100.0, 0.1)
    assert (depth[:10] == 0).all()


@pytest.mark.parametrize("tier", [1, 2])
def test_the_human_moves_the_servo_target_in_2d_or_3d(tier):
    world = make_world("drill_servo", depth="none", seed=tier)
    platform = world.object("platform")
    before = platform.T_world_obj.copy()
    end = world.perturb_target("platform", tier)
    world.clock.advance(end + 0.1)
    after = platform.T_world_obj
    assert np.linalg.norm(after[:2, 3] - before[:2, 3]) > 1e-3
    tilt = math.degrees(math.acos(np.clip(after[2, 2], -1, 1)))
    if tier == 1:
        assert after[2, 3] == pytest.approx(world.table_z) and tilt < 1e-6
    else:
        assert after[2, 3] > world.table_z + 0.02 and tilt <= 20.1


def test_a_mission_runs_in_a_chosen_scene_with_its_seed(write):
    from pogs_bt.runner import run_mission

    path = write(
        "m.yaml",
        "mission: s\nworld: {backend: sim, scene: shoe_rack, seed: 4}\n"
        "tree: {wait: {duration: 0.2}}\n",
    )
    result, run = run_mission(path, record=False)
    assert result.exit_code == 0
    assert run.world.scene_name == "shoe_rack" and run.world.seed == 4
    frame = run.world.cameras["static"].read()
    assert frame.t == pytest.approx(0.2, abs=1 / 15)

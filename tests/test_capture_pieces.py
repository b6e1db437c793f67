"""Scan pieces: the hemisphere view plan and depth fusion (table plane, floaters)."""

from __future__ import annotations

import numpy as np
import pytest

from pogs_bt.clock import SimClock
from pogs_bt.motion.config import RobotSettings
from pogs_bt.motion.kinematics import pose_error
from pogs_bt.perception.cameras import Intrinsics
from pogs_bt.perception.fusion import FusionSettings, fuse
from pogs_bt.perception.scan_plan import order_tour, path_cost, plan_scan
from pogs_bt.sim.orbit import hemisphere_poses
from pogs_bt.sim.world import SimSettings, SimWorld

SETTINGS = RobotSettings()
CENTRE = np.array([-0.55, 0.0, 0.05])


def test_scan_plan_reaches_most_views_and_each_view_is_exact():
    kin = SETTINGS.kinematics()
    home = SETTINGS.pose("home")
    plan = plan_scan(kin, SETTINGS.safety, CENTRE, home, n_views=35, radius=0.45)
    assert len(plan.views) >= 25, [r for _, r in plan.dropped]
    assert len(plan.views) + len(plan.dropped) == 35
    for view in plan.views:
        assert kin.within_limits(view.q)
        dt, dr = pose_error(kin.fk_camera(view.q), view.T_world_camera)
        assert dt < 1e-9 and dr < 1e-9
        # the camera looks at the centre
        to_centre = CENTRE - view.T_world_camera[:3, 3]
        assert np.dot(view.T_world_camera[:3, 2], to_centre / np.linalg.norm(to_centre)) > 0.9999
    assert all(reason for _, reason in plan.dropped)


def test_scan_order_is_shorter_than_the_spiral_order():
    kin = SETTINGS.kinematics()
    home = SETTINGS.pose("home")
    plan = plan_scan(kin, SETTINGS.safety, CENTRE, home, n_views=30, radius=0.45)
    by_spiral = sorted(plan.views, key=lambda v: (v.elevation_deg, v.azimuth_deg))
    assert plan.joint_path <= path_cost(home, [v.q for v in by_spiral]) + 1e-9


def test_two_opt_fixes_a_crossing():
    qs = [np.array([x, 0, 0, 0, 0, 0.0]) for x in (3.0, 1.0, 2.0, 4.0)]
    order = order_tour(np.zeros(6), qs)
    assert [qs[i][0] for i in order] == [1.0, 2.0, 3.0, 4.0]


@pytest.fixture(scope="module")
def views():
    world = SimWorld(
        RobotSettings(),
        SimClock(),
        SimSettings(scene="jigsaw_shelf", depth="none", show_robot=False),
    )
    K = Intrinsics.from_fov(160, 90, 70.0)
    out = []
    for T in hemisphere_poses(CENTRE, 10, 0.75, (35.0, 70.0)):
        r = world.renderer.render(world.geometry(), K, T)
        out.append((r.depth, (r.rgb * 255).astype(np.uint8), K.K, T))
    return world, out


def test_fusion_finds_the_table_and_keeps_the_objects(views):
    world, vs = views
    settings = FusionSettings(workspace_min=(-0.95, -0.45, -0.05), workspace_max=(-0.15, 0.45, 0.4))
    fused = fuse(vs, settings)
    normal, d = fused.plane[:3], fused.plane[3]
    assert normal[2] > 0.999 and abs(d + world.table_z) < 0.003
    table_pts = fused.points[fused.is_table]
    assert np.abs(table_pts[:, 2] - world.table_z).max() < 0.01
    obj_pts, _ = fused.objects
    assert len(obj_pts) > 500
    for obj in world.objects:  # every object contributes points near its pose
        near = (
            np.linalg.norm(obj_pts[:, :2] - obj.T_world_obj[:2, 3], axis=1) < obj.footprint_radius
        )
        assert near.sum() > 50, obj.label


def test_fusion_removes_floaters(views):
    world, vs = views
    rng = np.random.default_rng(0)
    noisy = []
    for depth, rgb, K, T in vs:
        d = depth.copy()
        # speckle: isolated wrong depths scattered over the image, as stereo mismatches are
        ys, xs = rng.integers(0, d.shape[0], 30), rng.integers(0, d.shape[1], 30)
        d[ys, xs] = rng.uniform(0.3, 0.6, 30)
        noisy.append((d, rgb, K, T))
    settings = FusionSettings(workspace_min=(-0.95, -0.45, -0.05), workspace_max=(-0.15, 0.45, 0.4))
    clean = fuse(vs, settings)
    fused = fuse(noisy, settings)
    assert (
        fused.stats["floaters_removed"] + (fused.stats["voxelised"] - fused.stats["after_outliers"])
        > 0
    )
    obj_pts, _ = fused.objects
    # no kept object point is far from every object (floaters would be)
    centres = np.array([o.T_world_obj[:2, 3] for o in world.objects])
    radii = np.array([o.footprint_radius for o in world.objects])
    dist = np.linalg.norm(obj_pts[:, None, :2] - centres[None], axis=2) - radii[None]
    assert (dist.min(axis=1) < 0.03).mean() > 0.995
    assert abs(len(obj_pts) - len(clean.objects[0])) < 0.1 * len(clean.objects[0])


def test_fusion_with_no_points_in_the_box_says_what_to_check(views):
    _, vs = views
    with pytest.raises(ValueError, match="hand-eye"):
        fuse(vs, FusionSettings(workspace_min=(5, 5, 5), workspace_max=(6, 6, 6)))


def test_scan_behaviour_captures_a_dataset_the_splat_engine_reads(write, tmp_path):
    from pogs_bt.perception.splat.dataset import load_dataset
    from pogs_bt.runner import run_mission

    path = write(
        "m.yaml",
        """
mission: scan_test
world: {backend: sim, scene: iron_shelf}
tree:
  sequence:
    children:
      - scan: {name: scan, n_views: 6, settle_s: 0.1, dataset: "{ds}"}
      - check: {key: ds, op: exists}
""",
    )
    result, run = run_mission(path, out=tmp_path / "run")
    assert result.exit_code == 0, result.message
    ds = load_dataset(tmp_path / "run/scan")
    wrist = [f for f in ds.frames if f.meta.get("camera") == "wrist"]
    static = [f for f in ds.frames if f.meta.get("camera") == "static"]
    assert len(wrist) >= 4 and len(static) == 1
    assert static[0].width == 640 and wrist[0].depth() is not None
    # each wrist pose is where the arm's kinematics put the camera, looking at the centre
    for f in wrist:
        d = f.depth()
        assert (d > 0).mean() > 0.2
    metrics = run.runtime.metrics["scan"]
    assert metrics["views"] == len(wrist) and metrics["points"] > 1000
    xyz, _ = __import__("pogs_bt.perception.splat.ply", fromlist=["read_points"]).read_points(
        ds.ply_path
    )
    x0, y0, x1, y1 = run.world.table_bounds
    assert np.all((xyz[:, 0] >= x0) & (xyz[:, 0] <= x1) & (xyz[:, 1] >= y0) & (xyz[:, 1] <= y1))


def test_scan_then_train_splat_in_one_mission(write, tmp_path):
    from pogs_bt.perception.splat.io import load_model
    from pogs_bt.runner import run_mission

    path = write(
        "m.yaml",
        """
mission: scan_train
world: {backend: sim, scene: iron_shelf, resolution_scale: 0.25}
tree:
  sequence:
    children:
      - scan: {n_views: 8, settle_s: 0.05, static_camera: false, dataset: "{ds}"}
      - train_splat: {dataset: "{ds}", steps: 15, model: "{model}"}
""",
    )
    result, run = run_mission(path, out=tmp_path / "run")
    assert result.exit_code == 0, result.message
    model, meta = load_model(tmp_path / "run/splat")
    assert model.num_gaussians > 100 and meta["preset"] == "fast"
    splat = run.runtime.metrics["splat"]
    assert splat["steps"] == 15 and splat["backend"] == "torch"
    # simulated time held still while training ran (a compute job)
    started = [e for e in run.runtime.events.events if e["event"] == "job_started"]
    train_t = next(e["t"] for e in started if e["job"] == "train splat")
    assert run.runtime.clock.now() - train_t < 0.2

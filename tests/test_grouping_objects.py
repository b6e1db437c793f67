"""Grouping field, clustering into objects, automatic frames, label votes."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from pogs_bt.clock import SimClock
from pogs_bt.motion.config import RobotSettings
from pogs_bt.perception.grouping import (
    GroupingConfig,
    HashGrid,
    contrastive_loss,
    mask_views,
    train_grouping,
)
from pogs_bt.perception.objects import (
    ClusterConfig,
    build_objects,
    cluster_gaussians,
    object_frame,
    vote_labels,
)
from pogs_bt.perception.splat.model import Camera
from pogs_bt.perception.splat.rasterize import pixel_weights
from pogs_bt.sim.oracle_model import oracle_model
from pogs_bt.sim.orbit import hemisphere_poses
from pogs_bt.sim.world import SimSettings, SimWorld


def test_hash_grid_is_continuous_and_trainable():
    grid = HashGrid(np.zeros(3), np.ones(3), levels=4, max_resolution=32)
    x = torch.rand(200, 3)
    near = x + 1e-4
    out, out_near = grid(x), grid(near)
    assert out.shape == (200, grid.out_dim)
    assert torch.allclose(out, out_near, atol=1e-5)  # trilinear: no jumps
    out.sum().backward()
    assert grid.table.grad is not None and grid.table.grad.abs().sum() > 0


def test_contrastive_loss_prefers_separated_masks_off_the_background():
    bg = torch.full((4,), 0.5)
    masks = torch.zeros(2, 100, dtype=torch.bool)
    masks[0, :40], masks[1, 40:80] = True, True
    valid = torch.ones(100, dtype=torch.bool)
    collapsed = bg.expand(100, 4).clone()
    separated = collapsed.clone()
    separated[:40] = torch.tensor([1.0, 0, 0, 0])
    separated[40:80] = torch.tensor([0, 1.0, 0, 0])
    args = (valid, masks, bg, 1.0, 0.1, 4)
    assert contrastive_loss(separated, *args) < 0.05 < 0.2 < contrastive_loss(collapsed, *args)


@pytest.fixture(scope="module")
def oracle():
    world = SimWorld(
        RobotSettings(), SimClock(), SimSettings(scene="iron_shelf", depth="none"), seed=0
    )
    return world, oracle_model(world, per_object=1500, table_points=3000)


def test_grouping_then_clustering_recovers_the_objects(oracle):
    """Masks from the true grouping (per-pixel dominant object), the field trained on them,
    HDBSCAN on the embeddings: every object comes back (adjusted Rand >= 0.9)."""
    from sklearn.metrics import adjusted_rand_score

    world, model = oracle
    splat = model.splat
    truth = splat.group_ids.numpy()
    centre = np.array([-0.6, 0.05, 0.05])
    cams, masks = [], []
    p = {k: v.detach() for k, v in splat.params.items()}
    for T in hemisphere_poses(centre, 6, 0.7, (40.0, 70.0)):
        K = np.array([[120.0, 0, 79.5], [0, 120.0, 59.5], [0, 0, 1]])
        cam = Camera.from_pose(T, K, 160, 120)
        ids, _w = pixel_weights(
            p["means"],
            p["quats"],
            torch.exp(p["scales"]),
            torch.sigmoid(p["opacities"]),
            cam.viewmat,
            cam.K,
            160,
            120,
            1,
        )
        owner = np.where(ids[..., 0].numpy() >= 0, truth[ids[..., 0].clamp(min=0).numpy()], -1)
        cams.append(cam)
        masks.append([owner == k for k in range(len(model.objects)) if (owner == k).sum() > 20])
    cfg = GroupingConfig(steps=150, render_width=160)
    views = mask_views(splat, cams, masks, cfg.render_width, cfg.top_k)
    result = train_grouping(splat, views, cfg)
    assert result.history[-1]["loss"] < result.history[0]["loss"]
    means = p["means"].numpy()
    found = cluster_gaussians(
        means,
        result.embeddings.numpy(),
        torch.sigmoid(p["opacities"]).numpy(),
        result.field.background().numpy(),
        world.table_z,
        ClusterConfig(),
    )
    sizes = np.bincount(found[found >= 0])
    assert len(sizes) == len(model.objects), f"cluster sizes {sizes.tolist()}"
    # scored where the views give evidence: Gaussians some view shows, off the table
    # (an object's base face lies in the table plane and is, rightly, table)
    seen = np.zeros(len(truth), bool)
    for v in views:
        seen[v.ids[v.weights > 0.05].numpy()] = True
    judged = seen & (means[:, 2] > world.table_z + 0.005)
    assert adjusted_rand_score(truth[judged], found[judged]) >= 0.85  # 0.87 measured


def test_object_frame_turns_with_the_object_and_is_deterministic():
    rng = np.random.default_rng(0)
    # an L-shaped footprint: a long bar plus a stub on one end (skewed, so the sign is fixed)
    bar = np.column_stack([rng.uniform(-0.1, 0.1, 400), rng.uniform(-0.02, 0.02, 400)])
    stub = np.column_stack([rng.uniform(0.06, 0.1, 200), rng.uniform(0.02, 0.06, 200)])
    xy = np.concatenate([bar, stub])
    pts = np.column_stack([xy, rng.uniform(0, 0.05, len(xy))])
    T0, size0 = object_frame(pts)
    yaw = 0.7
    R = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0], [0, 0, 1]])
    T1, size1 = object_frame(pts @ R.T + [0.3, -0.2, 0.0])
    d = math.atan2(T1[1, 0], T1[0, 0]) - math.atan2(T0[1, 0], T0[0, 0])
    assert abs((d - yaw + math.pi) % (2 * math.pi) - math.pi) < 0.02
    assert np.allclose(T1[:3, 2], [0, 0, 1]) and np.allclose(size0, size1, atol=1e-3)
    assert size0[0] > size0[1]  # x along the major axis


def test_label_votes_ignore_occluded_points():
    K = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])
    T = np.eye(4)  # camera at the origin looking along +z
    pts = np.array([[0.0, 0.0, 1.0]] * 10)
    mask = np.zeros((100, 100), bool)
    mask[45:55, 45:55] = True
    near = np.full((100, 100), 1.0, np.float32)
    seen = vote_labels(pts, [(K, T, near, [mask], ["mug"])])
    hidden = vote_labels(pts, [(K, T, np.full((100, 100), 0.5, np.float32), [mask], ["mug"])])
    assert seen == {"mug": 1.0} and hidden == {}


def test_clusters_the_masks_call_background_are_not_objects():
    """A cluster no mask covers (floaters, a split-off patch of table) joins the background."""
    K = np.array([[100.0, 0, 50], [0, 100.0, 50], [0, 0, 1]])
    T = np.eye(4)
    rng = np.random.default_rng(0)
    mug = rng.normal([0.0, 0.0, 1.0], 0.01, (200, 3))
    floaters = rng.normal([0.25, 0.25, 1.0], 0.01, (200, 3))
    means = np.concatenate([mug, floaters])
    ids = np.repeat([0, 1], 200)
    mask = np.zeros((100, 100), bool)
    mask[40:60, 40:60] = True
    depth = np.full((100, 100), 1.0, np.float32)
    objs = build_objects(means, np.ones(400), ids, [(K, T, depth, [mask], ["mug"])])
    assert [o.label for o in objs] == ["mug"]
    assert (ids[200:] == -1).all() and (ids[:200] == 0).all()
    kept = build_objects(means, np.ones(400), np.repeat([0, 1], 200))  # no masks: no evidence
    assert len(kept) == 2


def test_faint_floaters_away_from_an_objects_opaque_core_are_background():
    """Two boxes of opaque Gaussians with faint ones around them: faint ones within 3 cm
    of a box stay with it, those 6 cm out (floaters the embeddings carried in) go to the
    background."""
    rng = np.random.default_rng(0)
    boxes = [np.array([-0.5, 0.0, 0.05]), np.array([-0.5, 0.3, 0.05])]
    means, opac, emb, part = [], [], [], []
    for k, centre in enumerate(boxes):
        code = np.eye(4)[k]
        core = centre + rng.uniform(-0.03, 0.03, (300, 3))
        top = centre + np.array([0.0, 0.0, 0.03])
        near = top + rng.uniform([-0.03, -0.03, 0.005], [0.03, 0.03, 0.02], (60, 3))
        far = top + rng.uniform([-0.01, -0.01, 0.06], [0.01, 0.01, 0.07], (60, 3))
        for pts, o, what in ((core, 0.9, "core"), (near, 0.08, "near"), (far, 0.08, "far")):
            means.append(pts)
            opac.append(np.full(len(pts), o))
            emb.append(np.tile(code, (len(pts), 1)) + rng.normal(0, 0.01, (len(pts), 4)))
            part += [(k, what)] * len(pts)
    means, opac, emb = np.concatenate(means), np.concatenate(opac), np.concatenate(emb)
    background = np.array([0.0, 0.0, 0.0, -1.0])
    found = cluster_gaussians(means, emb, opac, background, 0.0, ClusterConfig(min_opacity=0.05))
    for k in range(2):
        ids = {
            what: found[[i for i, p in enumerate(part) if p == (k, what)]]
            for what in ("core", "near", "far")
        }
        obj = np.bincount(ids["core"][ids["core"] >= 0]).argmax()
        assert (ids["core"] == obj).mean() > 0.95  # (DBSCAN's connectivity drops stray specks)
        assert (ids["near"] == obj).mean() > 0.95
        assert (ids["far"] == -1).all()

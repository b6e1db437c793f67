"""2D instance masks: the simulated detector (with its errors) and label-free tabletop masks."""

from __future__ import annotations

import numpy as np
import pytest

from pogs_bt.clock import SimClock
from pogs_bt.motion.config import RobotSettings
from pogs_bt.perception.masks import TabletopMasks
from pogs_bt.sim.masks import SimDetector, SimDetectorErrors
from pogs_bt.sim.world import SimSettings, SimWorld


@pytest.fixture(scope="module")
def frame_and_world():
    world = SimWorld(
        RobotSettings(),
        SimClock(),
        SimSettings(scene="jigsaw_shelf", depth="sensor", depth_noise=0.0, show_robot=False),
    )
    return world.cameras["static"].read(), world


def test_perfect_detector_returns_each_visible_object_with_its_label(frame_and_world):
    frame, world = frame_and_world
    dets = SimDetector().detect(frame)
    assert sorted(d.label for d in dets) == sorted(o.label for o in world.objects)
    inst = frame.extras["instance"]
    for d in dets:
        iid = next(o.instance_id for o in world.objects if o.label == d.label)
        assert np.array_equal(d.mask, inst == iid)


def test_detector_errors_miss_shrink_grow_and_merge(frame_and_world):
    frame, _ = frame_and_world
    perfect = {d.label: d.mask.sum() for d in SimDetector().detect(frame)}
    missed = [
        len(SimDetector(SimDetectorErrors(miss_rate=0.5), seed=s).detect(frame)) for s in range(20)
    ]
    assert min(missed) < len(perfect) and max(missed) <= len(perfect)
    assert 0.3 < np.mean(missed) / len(perfect) < 0.7
    eroded = {
        d.label: d.mask.sum() for d in SimDetector(SimDetectorErrors(edge_px=-2)).detect(frame)
    }
    dilated = {
        d.label: d.mask.sum() for d in SimDetector(SimDetectorErrors(edge_px=2)).detect(frame)
    }
    for label, area in perfect.items():
        assert eroded.get(label, 0) < area < dilated[label]


def test_merging_joins_touching_masks_only(frame_and_world):
    from dataclasses import replace

    shared, _ = frame_and_world
    inst = np.full_like(shared.extras["instance"], -1)
    # two synthetic touching blobs and one far away
    inst[10:30, 10:30], inst[10:30, 30:50], inst[100:120, 200:220] = 1, 2, 3
    frame = replace(shared, extras={"instance": inst, "labels": {1: "a", 2: "b", 3: "c"}})
    dets = SimDetector(SimDetectorErrors(merge_rate=1.0)).detect(frame)
    assert len(dets) == 2
    big = max(dets, key=lambda d: d.mask.sum())
    assert big.mask.sum() == 800


def test_tabletop_masks_find_objects_without_labels(frame_and_world):
    _, world = frame_and_world
    frame = world.cameras["static"].read()
    plane = np.array([0.0, 0.0, 1.0, -world.table_z])
    dets = TabletopMasks(plane).detect(frame)
    assert all(d.label == "" for d in dets)
    inst = frame.extras["instance"]
    # every object is mostly covered by one tabletop mask
    for obj in world.objects:
        truth = inst == obj.instance_id
        best = max((d.mask & truth).sum() / truth.sum() for d in dets)
        assert best > 0.7, obj.label


def test_tabletop_masks_need_depth(frame_and_world):
    frame, _ = frame_and_world
    from dataclasses import replace

    with pytest.raises(ValueError, match="no depth"):
        TabletopMasks(np.array([0, 0, 1.0, 0])).detect(replace(frame, depth=None))

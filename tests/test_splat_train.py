"""Training, datasets, files and the splat CLI, on a small simulator dataset."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

from pogs_bt.cli import main
from pogs_bt.perception.splat.dataset import load_dataset
from pogs_bt.perception.splat.io import (
    FORMAT_VERSION,
    ModelFormatError,
    export_ply,
    load_model,
    save_model,
)
from pogs_bt.perception.splat.model import GaussianModel, nearest_neighbour_distance
from pogs_bt.perception.splat.ply import read_points, read_vertices
from pogs_bt.perception.splat.train import make_config, ssim, train
from pogs_bt.sim.orbit import make_orbit_dataset


@pytest.fixture(scope="module")
def small_dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("ds")
    make_orbit_dataset(
        "iron_shelf",
        out,
        n_views=10,
        width=128,
        height=72,
        depth="true",
        max_points=4000,
        voxel=0.008,
    )
    return load_dataset(out)


def test_dataset_round_trips_poses_intrinsics_depth_and_points(small_dataset):
    ds = small_dataset
    meta = json.loads((ds.root / "transforms.json").read_text())
    assert meta["camera_model"] == "OPENCV" and len(ds.frames) == 10
    f = ds.frames[0]
    # OpenCV camera looks along +z towards the scene centre, which is below it
    assert f.T_world_camera[2, 2] < 0
    assert f.image().shape == (72, 128, 3) and f.depth().shape == (72, 128)
    valid = f.depth() > 0
    assert valid.mean() > 0.3 and np.all(f.depth()[valid] < 2.0)
    xyz, rgb = read_points(ds.ply_path)
    assert len(xyz) <= 4000 and rgb.min() >= 0 and rgb.max() <= 1
    train_ids, test_ids = ds.split(8)
    assert test_ids == [4] and 4 not in train_ids


def test_training_reduces_the_loss_and_densifies(small_dataset):
    cfg = make_config(
        "fast",
        steps=120,
        resolution_scale=1.0,
        refine_start=20,
        refine_stop=100,
        refine_every=20,
        report_every=10,
        holdout_every=5,
        device="cpu",
    )
    seen = []
    result = train(small_dataset, cfg, progress=seen.append)
    first, last = result.history[0], result.history[-1]
    assert last["loss"] < 0.6 * first["loss"]
    assert last["psnr"] > first["psnr"] + 5
    assert result.heldout_psnr is not None and result.heldout_psnr > 18
    assert result.model.num_gaussians != 4000 or any(h["gaussians"] != 4000 for h in result.history)
    assert seen and seen[-1]["total"] == 120 and result.backend == "torch"


def test_training_can_be_cancelled_between_steps(small_dataset):
    calls = {"n": 0}

    def stop() -> bool:
        calls["n"] += 1
        return calls["n"] > 5

    result = train(small_dataset, make_config("fast", steps=500, device="cpu"), should_stop=stop)
    assert result.steps <= 6


def _with_teacher(small_dataset, tmp_path):
    """A copy of the dataset with a teacher that is a smooth function of the image."""
    import shutil

    root = tmp_path / "ds"
    shutil.copytree(small_dataset.root, root)
    meta = json.loads((root / "transforms.json").read_text())
    (root / "features").mkdir()
    for i, f in enumerate(meta["frames"]):
        img = load_dataset(root).frames[i].image()
        teacher = img[::4, ::4, :2] * 2 - 1  # 18 x 32 x 2, its own (lower) resolution
        np.save(root / f"features/{i:04d}.npy", teacher.astype(np.float16))
        f["feature_file_path"] = f"features/{i:04d}.npy"
    (root / "transforms.json").write_text(json.dumps(meta))
    return load_dataset(root)


def test_features_start_from_the_teacher_not_from_zero(small_dataset, tmp_path):
    from pogs_bt.perception.splat.model import Camera, GaussianModel
    from pogs_bt.perception.splat.ply import read_points
    from pogs_bt.perception.splat.train import load_views, seed_features

    ds = _with_teacher(small_dataset, tmp_path)
    xyz, rgb = read_points(ds.ply_path)
    model = GaussianModel.from_points(xyz, rgb, 2, 0, 0.5, "cpu")
    views = load_views(ds, list(range(len(ds.frames))), 1.0, torch.device("cpu"))
    assert seed_features(model, views) > 0.5 * len(xyz)
    f = ds.frames[0]
    with torch.no_grad():
        out = model.render(
            [Camera.from_pose(f.T_world_camera, f.K, f.width, f.height)], with_features=True
        )
    rendered, teacher = out.features[0][::4, ::4].numpy(), f.features()
    seen = out.alpha[0, ::4, ::4, 0].numpy() > 0.9
    # before any training step the rendered features are at the teacher's scale and place
    ratio = (
        np.linalg.norm(rendered[seen], axis=-1).mean()
        / np.linalg.norm(teacher[seen], axis=-1).mean()
    )
    assert 0.6 < ratio < 1.3, ratio
    assert np.abs(rendered - teacher)[seen].mean() < 0.3


def test_feature_distillation_learns_teacher_features(small_dataset, tmp_path):
    ds = _with_teacher(small_dataset, tmp_path)
    cfg = make_config(
        "fast",
        steps=150,
        resolution_scale=1.0,
        refine_start=1000,
        report_every=50,
        device="cpu",
        feature_lambda=1.0,
        lr_features=0.02,
    )
    result = train(ds, cfg)
    assert result.model.feature_dim == 2
    from pogs_bt.perception.splat.model import Camera

    f = ds.frames[0]
    cam = Camera.from_pose(f.T_world_camera, f.K, f.width, f.height)
    with torch.no_grad():
        out = result.model.render([cam], with_features=True)
    rendered = out.features[0][::4, ::4].numpy()
    teacher = f.features()
    err = np.abs(rendered - teacher)[out.alpha[0, ::4, ::4, 0].numpy() > 0.9]
    assert err.mean() < 0.25  # teacher values span [-1, 1]


def test_seed_scales_are_the_mean_distance_to_the_three_nearest_other_points():
    rng = np.random.default_rng(3)
    pts = rng.random((300, 3))
    pts[7] = pts[8]  # a duplicate is a neighbour at distance 0, not the point itself
    d = np.linalg.norm(pts[:, None] - pts[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    expected = np.sort(d, axis=1)[:, :3].mean(axis=1)
    got = nearest_neighbour_distance(torch.as_tensor(pts, dtype=torch.float32))
    assert got.dtype == torch.float32 and got.shape == (300,)
    np.testing.assert_allclose(got.numpy(), expected, rtol=1e-5)
    assert got[7] < expected.mean() and got[7] == got[8]
    model = GaussianModel.from_points(pts, rng.random((300, 3)), scale_factor=0.5)
    scales = model.params["scales"][:, 0].detach().exp().numpy()
    np.testing.assert_allclose(scales, 0.5 * np.maximum(expected, 1e-4), rtol=1e-4)
    two = nearest_neighbour_distance(torch.tensor([[0.0, 0, 0], [0, 0, 2.0]]))
    assert two.tolist() == [2.0, 2.0]  # fewer points than k: all the others


def test_save_load_round_trip_and_newer_format_refused(tmp_path):
    model = GaussianModel.from_points(np.random.rand(50, 3), np.random.rand(50, 3), feature_dim=4)
    model.group_ids[:10] = 2
    save_model(model, tmp_path / "m", {"preset": "fast"})
    loaded, meta = load_model(tmp_path / "m")
    for k, v in model.params.items():
        assert torch.equal(loaded.params[k], v.detach())
    assert torch.equal(loaded.group_ids, model.group_ids) and meta["preset"] == "fast"
    meta_path = tmp_path / "m/meta.json"
    data = json.loads(meta_path.read_text())
    data["format_version"] = FORMAT_VERSION + 1
    meta_path.write_text(json.dumps(data))
    with pytest.raises(ModelFormatError, match="newer pogs-bt"):
        load_model(tmp_path / "m")


def test_export_is_a_standard_3dgs_ply(tmp_path):
    model = GaussianModel.from_points(np.random.rand(20, 3), np.random.rand(20, 3), sh_degree=3)
    path = export_ply(model, tmp_path / "s.ply")
    v = read_vertices(path)
    expected = (
        ["x", "y", "z", "nx", "ny", "nz", "f_dc_0", "f_dc_1", "f_dc_2"]
        + [f"f_rest_{i}" for i in range(45)]
        + ["opacity", "scale_0", "scale_1", "scale_2", "rot_0", "rot_1", "rot_2", "rot_3"]
    )
    assert list(v) == expected
    assert np.allclose(v["x"], model.params["means"][:, 0].detach().numpy())
    assert np.allclose(v["scale_0"], model.params["scales"][:, 0].detach().numpy())


def test_ssim_is_one_for_identical_images_and_lower_for_noise():
    img = torch.rand(32, 32, 3)
    assert ssim(img, img).item() == pytest.approx(1.0, abs=1e-5)
    assert ssim(img, (img + 0.3 * torch.randn_like(img)).clamp(0, 1)).item() < 0.8


def test_cli_trains_renders_and_exports(small_dataset, tmp_path, capsys):
    out = tmp_path / "model"
    assert (
        main(
            [
                "splat",
                "train",
                str(small_dataset.root),
                "--preset",
                "fast",
                "-o",
                str(out),
                "--set",
                "steps=30",
                "--set",
                "resolution_scale=1.0",
            ]
        )
        == 0
    )
    assert (out / "model.safetensors").is_file() and (out / "splat.ply").is_file()
    assert "held-out PSNR" in capsys.readouterr().out
    png = tmp_path / "v.png"
    assert main(["splat", "render", str(out), "--view", "2", "-o", str(png), "--side-by-side"]) == 0
    import cv2

    assert cv2.imread(str(png)).shape == (72, 256, 3)
    assert main(["splat", "render", str(out), "--view", "99", "-o", str(png)]) != 0
    assert main(["splat", "train", str(tmp_path / "nowhere"), "-o", str(out)]) == 2
    assert main(["splat", "export", str(out), "-o", str(tmp_path / "x.ply")]) == 0


def test_training_runs_as_a_cancellable_job_with_progress(small_dataset):
    import time

    from pogs_bt.jobs import JobState
    from pogs_bt.perception.splat.train import train_job

    job = train_job(small_dataset, make_config("fast", steps=10_000, report_every=1, device="cpu"))
    job.start()
    deadline = time.monotonic() + 60
    while "step" not in job.message and time.monotonic() < deadline:
        time.sleep(0.05)
    assert "PSNR" in job.message and job.progress is not None
    job.cancel()
    assert job.join(30)
    assert job.state in (JobState.CANCELLED, JobState.SUCCEEDED)
    assert job.result is None or job.result.steps < 10_000

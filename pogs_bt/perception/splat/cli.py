"""``pogs-bt splat ...``: train, render and export splats outside missions."""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from pogs_bt.errors import PogsError


def _frames_meta(dataset) -> list[dict]:
    return [
        {
            "T_world_camera": f.T_world_camera.tolist(),
            "K": f.K.tolist(),
            "width": f.width,
            "height": f.height,
            "image": str(f.image_path),
        }
        for f in dataset.frames
    ]


def cmd_train(args: argparse.Namespace) -> int:
    from rich.progress import (
        BarColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    from pogs_bt.mission.yamlpos import parse_scalar
    from pogs_bt.perception.splat.dataset import load_dataset
    from pogs_bt.perception.splat.io import export_ply, save_model
    from pogs_bt.perception.splat.train import config_dict, make_config, train

    try:
        dataset = load_dataset(args.dataset)
        overrides = {}
        for item in args.set:
            key, _, value = item.partition("=")
            overrides[key.strip()] = parse_scalar(value)
        config = make_config(args.preset, **overrides)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        raise PogsError(str(exc).strip("'\"")) from None
    columns = (
        TextColumn("[bold]training[/bold]"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TextColumn("{task.fields[status]}"),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
    )
    with Progress(*columns) as bar:
        task = bar.add_task("train", total=config.steps, status="")

        def progress(rec: dict) -> None:
            bar.update(
                task,
                completed=rec["step"] + 1,
                status=f"loss {rec['loss']:.3f}  PSNR {rec['psnr']:.1f} dB  {rec['gaussians']} G",
            )

        t0 = time.monotonic()
        result = train(dataset, config, progress=progress)
    out = Path(args.output)
    meta = {
        "preset": config.preset,
        "backend": result.backend,
        "config": config_dict(config),
        "frames": _frames_meta(dataset),
        "dataset": str(Path(args.dataset).resolve()),
        "heldout_psnr": result.heldout_psnr,
        "train_seconds": round(time.monotonic() - t0, 1),
    }
    save_model(result.model, out, meta)
    export_ply(result.model, out / "splat.ply")
    held = f"{result.heldout_psnr:.2f} dB" if result.heldout_psnr is not None else "n/a"
    print(
        f"trained {result.steps} steps in {result.seconds:.0f} s ({result.backend}); "
        f"{result.model.num_gaussians} Gaussians; held-out PSNR {held} -> {out}"
    )
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    import cv2
    import numpy as np
    import torch

    from pogs_bt.perception.splat.io import load_model
    from pogs_bt.perception.splat.model import Camera
    from pogs_bt.perception.splat.rasterize import choose_backend, resolve_device

    device = resolve_device(args.device)
    try:
        model, meta = load_model(args.model, device)
    except (FileNotFoundError, ValueError) as exc:
        raise PogsError(str(exc)) from None
    frames = meta.get("frames", [])
    if not 0 <= args.view < len(frames):
        raise PogsError(
            f"--view {args.view}: the model has {len(frames)} views (0..{len(frames) - 1})"
        )
    f = frames[args.view]
    cam = Camera.from_pose(
        np.array(f["T_world_camera"]), np.array(f["K"]), f["width"], f["height"], device
    )
    if args.scale != 1.0:
        cam = cam.scaled(args.scale)
    with torch.no_grad():
        out = model.render([cam], backend=choose_backend(device))
    rgb = (out.rgb[0].clamp(0, 1).cpu().numpy() * 255).astype(np.uint8)
    if args.side_by_side and Path(f["image"]).is_file():
        captured = cv2.cvtColor(cv2.imread(f["image"]), cv2.COLOR_BGR2RGB)
        captured = cv2.resize(captured, (rgb.shape[1], rgb.shape[0]), interpolation=cv2.INTER_AREA)
        rgb = np.concatenate([captured, rgb], axis=1)
    Path(args.output).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(args.output, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    print(f"wrote {args.output}")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    from pogs_bt.perception.splat.io import export_ply, load_model

    try:
        model, _ = load_model(args.model)
    except (FileNotFoundError, ValueError) as exc:
        raise PogsError(str(exc)) from None
    print(f"wrote {export_ply(model, args.output)} ({model.num_gaussians} Gaussians)")
    return 0


def register(sub) -> None:
    splat = sub.add_parser(
        "splat",
        help="train, render and export Gaussian splats",
        description="The splat engine outside missions.",
    )
    ssub = splat.add_subparsers(dest="splat_command", metavar="SPLAT_COMMAND", required=True)
    p = ssub.add_parser(
        "train",
        help="train a splat on a transforms.json dataset",
        description="Train on a dataset (nerfstudio transforms.json, images, optional "
        "depths and teacher features, a seed points.ply); writes model.safetensors, "
        "meta.json and a 3DGS splat.ply.",
    )
    p.set_defaults(fn=cmd_train)
    p.add_argument("dataset", help="folder with transforms.json")
    p.add_argument("--preset", default="fast", choices=["fast", "full"])
    p.add_argument("-o", "--output", required=True, help="model folder to write")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a training setting, e.g. steps=500 device=cuda",
    )
    p = ssub.add_parser(
        "render",
        help="render one of the model's training views",
        description="Render a model from one of its training cameras to a PNG.",
    )
    p.set_defaults(fn=cmd_render)
    p.add_argument("model", help="model folder")
    p.add_argument("--view", type=int, default=0)
    p.add_argument("-o", "--output", required=True)
    p.add_argument("--scale", type=float, default=1.0, help="resolution scale")
    p.add_argument("--device", default="auto")
    p.add_argument("--side-by-side", action="store_true", help="captured image beside the render")
    p = ssub.add_parser(
        "export", help="write the standard 3DGS .ply", description="Export a 3DGS PLY."
    )
    p.set_defaults(fn=cmd_export)
    p.add_argument("model")
    p.add_argument("-o", "--output", required=True)

"""Splat training speed and quality per preset and backend, plus a feature-render timing.

Prints a table: backend, preset, steps, time per step, total time, Gaussians, held-out
PSNR. The baseline in the same run is the torch backend (where gsplat is available,
both run on the same GPU and the ratio is printed). With ``--feature-bench`` on CUDA
it also times forward+backward of a 64-channel feature render at 640x480 for 200k
Gaussians (random data), for both backends, and a 32-channel and a half-size crop
variant.

    python bench/train.py --dataset DIR [--presets fast full] [--backends torch gsplat]
    python bench/train.py --make-dataset DIR --scene iron_shelf   # synthetic, from the simulator
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch


def make_dataset(out: Path, scene: str, views: int) -> None:
    from pogs_bt.sim.orbit import make_orbit_dataset

    make_orbit_dataset(scene, out, n_views=views, width=640, height=360)
    print(f"wrote {out} ({views} views of {scene})")


def bench_training(
    dataset_dir: Path, presets: list[str], backends: list[str], overrides: dict, device: str
) -> list[dict]:
    from pogs_bt.perception.splat.dataset import load_dataset
    from pogs_bt.perception.splat.train import make_config, train

    dataset = load_dataset(dataset_dir)
    rows = []
    for preset in presets:
        for backend in backends:
            cfg = make_config(
                preset, backend=backend, device=device, report_every=10**9, **overrides
            )
            t0 = time.monotonic()
            result = train(dataset, cfg)
            total = time.monotonic() - t0
            rows.append(
                {
                    "backend": backend,
                    "preset": preset,
                    "steps": result.steps,
                    "ms_per_step": 1e3 * result.seconds / max(result.steps, 1),
                    "total_s": total,
                    "gaussians": result.model.num_gaussians,
                    "heldout_psnr": result.heldout_psnr,
                }
            )
            print(rows[-1], flush=True)
    return rows


def bench_feature_render(
    n: int = 200_000, channels: int = 64, width: int = 640, height: int = 480, reps: int = 20
) -> None:
    from pogs_bt.perception.splat.rasterize import gsplat_available, rasterize

    dev = "cuda"
    torch.manual_seed(0)
    means = torch.randn(n, 3, device=dev) * 0.4 + torch.tensor([0, 0, 2.5], device=dev)
    quats = torch.randn(n, 4, device=dev)
    scales = torch.rand(n, 3, device=dev) * 0.01 + 0.002
    opac = torch.rand(n, device=dev) * 0.9 + 0.05
    feats = torch.randn(n, channels, device=dev, requires_grad=True)
    V = torch.eye(4, device=dev)[None]
    K = torch.tensor([[[500.0, 0, width / 2], [0, 500, height / 2], [0, 0, 1]]], device=dev)
    backends = ["gsplat", "torch"] if gsplat_available() else ["torch"]
    print(f"feature render fwd+bwd, {n} Gaussians, CUDA {torch.cuda.get_device_name()}")
    for backend in backends:
        for ch, w, h in (
            (channels, width, height),
            (32, width, height),
            (channels, width // 2, height // 2),
        ):
            f = feats[:, :ch].detach().clone().requires_grad_(True)
            Kc = K.clone()
            Kc[:, :2] *= w / width
            times = []
            for i in range(reps + 3):
                torch.cuda.synchronize()
                t0 = time.perf_counter()
                r = rasterize(means, quats, scales, opac, V, Kc, w, h, features=f, backend=backend)
                r.features.square().mean().backward()
                torch.cuda.synchronize()
                if i >= 3:
                    times.append(time.perf_counter() - t0)
            times.sort()
            print(
                f"  {backend:6s} {ch:3d} ch {w}x{h}: median {1e3 * times[len(times) // 2]:7.2f} ms"
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--dataset", type=Path)
    parser.add_argument("--make-dataset", type=Path)
    parser.add_argument("--scene", default="iron_shelf")
    parser.add_argument("--views", type=int, default=32)
    parser.add_argument("--presets", nargs="+", default=["fast"])
    parser.add_argument("--backends", nargs="+", default=None)
    parser.add_argument("--device", default="auto")
    parser.add_argument("--steps", type=int, default=None, help="override the preset's steps")
    parser.add_argument("--feature-bench", action="store_true")
    args = parser.parse_args()
    if args.make_dataset:
        make_dataset(args.make_dataset, args.scene, args.views)
        if not args.dataset:
            return
    if args.feature_bench:
        if not torch.cuda.is_available():
            print("feature render benchmark: no CUDA device here, skipped")
        else:
            bench_feature_render()
    if args.dataset:
        from pogs_bt.perception.splat.rasterize import gsplat_available

        backends = args.backends or (["torch", "gsplat"] if gsplat_available() else ["torch"])
        overrides = {"steps": args.steps} if args.steps else {}
        rows = bench_training(args.dataset, args.presets, backends, overrides, args.device)
        print(
            f"\n{'backend':8s} {'preset':6s} {'steps':>6s} {'ms/step':>8s} {'total s':>8s} "
            f"{'Gaussians':>9s} {'held-out PSNR':>14s}"
        )
        for r in rows:
            psnr = f"{r['heldout_psnr']:.2f} dB" if r["heldout_psnr"] is not None else "-"
            print(
                f"{r['backend']:8s} {r['preset']:6s} {r['steps']:6d} {r['ms_per_step']:8.1f} "
                f"{r['total_s']:8.1f} {r['gaussians']:9d} {psnr:>14s}"
            )
        by = {(r["backend"], r["preset"]): r for r in rows}
        for preset in args.presets:
            if ("torch", preset) in by and ("gsplat", preset) in by:
                ratio = by[("torch", preset)]["ms_per_step"] / by[("gsplat", preset)]["ms_per_step"]
                print(f"{preset}: gsplat is {ratio:.1f}x faster per step than the torch backend")


if __name__ == "__main__":
    main()

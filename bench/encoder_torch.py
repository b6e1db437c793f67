"""The colour_texture encoder, numpy/OpenCV (today's CPU front end) against torch (for a
GPU frame pipeline), on the same frames: ms a frame each and the ratio.

    python bench/encoder_torch.py [--device cpu|cuda] [--size 360x640] [--frames 20]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from pogs_bt.perception.encoders import ColourTextureEncoder
from pogs_bt.perception.encoders_torch import ColourTextureTorch


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--size", default="360x640", help="H x W of the frame")
    ap.add_argument("--frames", type=int, default=20)
    a = ap.parse_args()
    h, w = (int(v) for v in a.size.split("x"))
    rng = np.random.default_rng(0)
    frames = [rng.random((h, w, 3)).astype(np.float32) for _ in range(4)]
    numpy_enc, torch_enc = ColourTextureEncoder(), ColourTextureTorch()
    on_device = [torch.from_numpy(f).to(a.device) for f in frames]
    sync = torch.cuda.synchronize if a.device.startswith("cuda") else (lambda: None)
    for f in on_device:  # warm up (kernels, caches)
        torch_enc.encode(f)
    sync()
    t0 = time.perf_counter()
    for k in range(a.frames):
        numpy_enc.encode(frames[k % 4])
    t_np = (time.perf_counter() - t0) / a.frames
    t0 = time.perf_counter()
    for k in range(a.frames):
        torch_enc.encode(on_device[k % 4])
    sync()
    t_torch = (time.perf_counter() - t0) / a.frames
    diff = float(
        (torch_enc.encode(on_device[0]).cpu() - torch.from_numpy(numpy_enc.encode(frames[0])))
        .abs()
        .max()
    )
    print(f"{h}x{w}, {a.frames} frames, torch on {a.device}, {torch.get_num_threads()} threads")
    print(f"numpy/OpenCV {1000 * t_np:.2f} ms a frame, torch {1000 * t_torch:.2f} ms")
    print(f"torch/numpy time {t_torch / t_np:.3f}; largest feature difference {diff:.2e}")


if __name__ == "__main__":
    main()

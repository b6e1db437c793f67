"""Tracker throughput on a GPU: gsplat vs the torch rasteriser, same model, same frames.

Needs only torch, numpy, OpenCV and gsplat (no simulator): the observations are the
model's own renders with every object moved a little each frame (a known motion), so
the numbers are the tracker's cost and its error on a motion it can follow.

    python bench/tracking_gpu.py MODEL_DIR [--frames 60] [--width 320] [--iterations 8]
"""

from __future__ import annotations

import argparse
import math
import time

import numpy as np
import torch

from pogs_bt.geometry import pose_error, rot_z
from pogs_bt.perception.scene_model import SceneModel
from pogs_bt.perception.splat.model import Camera
from pogs_bt.perception.tracking.tracker import Observation, Tracker, TrackerConfig


def look_at(eye, target):
    f = np.asarray(target, float) - eye
    f /= np.linalg.norm(f)
    r = np.cross(f, [0, 0, 1.0])
    r /= np.linalg.norm(r)
    d = np.cross(f, r)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = r, d, f, eye
    return T


def synthetic_obs(tracker: Tracker, poses, T_cam, width: int, t: float) -> Observation:
    h = width * 9 // 16
    fx = width / 2 / math.tan(math.radians(35))
    K = np.array([[fx, 0, width / 2 - 0.5], [0, fx, h / 2 - 0.5], [0, 0, 1.0]])
    cam = Camera.from_pose(T_cam, K, width, h, tracker.device)
    probe = Observation(t, cam, None, None, None, None, T_cam)  # type: ignore[arg-type]
    with torch.no_grad():
        r = tracker.fit.render(probe, poses)
    depth = r["depth"] * (r["alpha_all"] > 0.5)
    above = r["alpha"] > 0.5
    return Observation(t, cam, r.get("features"), depth, above, np.zeros((h, width, 3)), T_cam)


def make_tracker(
    model, backend: str, width: int, iterations: int, compile: str | None, fused: bool = True
) -> Tracker:
    """``compile``: None (eager) or a torch.compile mode for the stages around the
    rasteriser (TrackerConfig.compile_mode); ``fused``: the Triton loss where it can run."""
    return Tracker(
        model,
        TrackerConfig(
            iterations=iterations,
            width=width,
            backend=backend,
            compile=compile is not None,
            compile_mode=compile or "default",
            fused_loss=fused,
        ),
    )


def run(
    model,
    backend: str,
    frames: int,
    width: int,
    iterations: int,
    compile: str | None = None,
    fused: bool = True,
) -> dict:
    """The tracker's step time and error on the synthetic motion."""
    tracker = make_tracker(model, backend, width, iterations, compile, fused)
    T_cam = look_at(np.array([-1.25, 0.0, 0.6]), np.array([-0.55, 0.0, 0.0]))
    true = [t.T_world_obj.copy() for t in tracker.tracks]
    times, errs = [], []
    for k in range(frames):
        for T in true:  # every object: 4 mm and 1 degree a frame
            T[:3, :3] = rot_z(math.radians(1.0)) @ T[:3, :3]
            T[:3, 3] += [0.004, 0.002, 0.0]
        obs = synthetic_obs(tracker, true, T_cam, width, 0.2 * k)
        if tracker.device.type == "cuda":
            torch.cuda.synchronize()
        t0 = time.perf_counter()
        tracker.step(obs)
        if tracker.device.type == "cuda":
            torch.cuda.synchronize()
        times.append(time.perf_counter() - t0)
        errs += [
            pose_error(tr.T_world_obj, T)[0] for tr, T in zip(tracker.tracks, true, strict=True)
        ]
    steady = times[3:] if len(times) > 5 else times  # (compiling happens in the first)
    return {
        "backend": backend + (f" + compile {compile}" if compile else ""),
        "loss": tracker.fit.loss_kind,
        "objects": tracker.G,
        "gaussians": len(tracker.fit.idx),
        "step_ms": 1000 * float(np.median(steady)),
        "hz": 1.0 / float(np.median(steady)),
        "trans_err_mm": 1000 * float(np.mean(errs)),
    }


def phases(tracker: Tracker) -> list[tuple[object, str]]:
    """(owner, method) of the parts of a step timed or counted apart (also by
    ``op_count.py``): the fitter's optimisation and batched assessment, the tracker's
    hold-still choice, turn search and overlap check."""
    return [
        (tracker.fit, "optimise"),
        (tracker.fit, "assess_sets"),
        (tracker, "hold_still"),
        (tracker, "_turn_search"),
        (tracker, "_resolve_overlaps"),
    ]


def phase_breakdown(
    model,
    backend: str,
    frames: int,
    width: int,
    iterations: int,
    compile: str | None = None,
    fused: bool = True,
) -> None:
    """Where a step's time goes: each phase timed with the GPU drained before and after
    (slower in all than an untimed step, but it shows the fixed cost beside the
    per-iteration one), then the top operators by self CPU time from torch.profiler and
    the number of kernel launches."""
    tracker = make_tracker(model, backend, width, iterations, compile, fused)
    sync = torch.cuda.synchronize if tracker.device.type == "cuda" else (lambda: None)
    spent: dict[str, list[float]] = {}
    for owner, name in phases(tracker):
        fn = getattr(owner, name)

        def timed(*a, _fn=fn, _name=name, **kw):
            sync()
            t0 = time.perf_counter()
            out = _fn(*a, **kw)
            sync()
            spent.setdefault(_name, []).append(time.perf_counter() - t0)
            return out

        setattr(owner, name, timed)
    T_cam = look_at(np.array([-1.25, 0.0, 0.6]), np.array([-0.55, 0.0, 0.0]))
    true = [t.T_world_obj.copy() for t in tracker.tracks]
    totals = []
    for k in range(frames):
        for T in true:
            T[:3, :3] = rot_z(math.radians(1.0)) @ T[:3, :3]
            T[:3, 3] += [0.004, 0.002, 0.0]
        obs = synthetic_obs(tracker, true, T_cam, width, 0.2 * k)
        if k == 3:
            spent.clear()
            totals.clear()
        sync()
        t0 = time.perf_counter()
        tracker.step(obs)
        sync()
        totals.append(time.perf_counter() - t0)
    label = backend + (f" + compile {compile}" if compile else "")
    print(
        f"phases ({label}, loss {tracker.fit.loss_kind}, {iterations} iterations, width {width}), "
        "median ms per step:"
    )
    print(f"  step total {1000 * np.median(totals):.2f}")
    for name, ts in spent.items():
        per_step = len(ts) / max(len(totals), 1)
        print(f"  {name:18s} {1000 * np.median(ts):.2f} x {per_step:.1f} a step")
    from torch.profiler import ProfilerActivity, profile

    acts = [ProfilerActivity.CPU] + (
        [ProfilerActivity.CUDA] if tracker.device.type == "cuda" else []
    )
    obs = synthetic_obs(tracker, true, T_cam, width, 0.2 * frames)
    with profile(activities=acts) as prof:
        for _ in range(5):
            tracker.step(obs)
        sync()
    averages = prof.key_averages()
    print(averages.table(sort_by="self_cpu_time_total", row_limit=25))
    launches = sum(
        e.count
        for e in averages
        if e.key in ("cudaLaunchKernel", "cuLaunchKernel", "cudaGraphLaunch")
        or "LaunchKernel" in e.key
    )
    print(f"kernel launches (incl. graph launches) in 5 steps: {launches}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("model")
    ap.add_argument("--frames", type=int, default=40)
    ap.add_argument("--width", type=int, default=320)
    ap.add_argument("--iterations", type=int, default=8)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument(
        "--phases", action="store_true", help="time each phase of a step and profile it"
    )
    ap.add_argument(
        "--compile",
        action="store_true",
        help="also gsplat with the tensor math around it compiled (TrackerConfig.compile), "
        "in torch.compile's default and reduce-overhead (CUDA graph) modes",
    )
    ap.add_argument(
        "--skip-torch", action="store_true", help="leave out the torch-rasteriser baseline"
    )
    ap.add_argument(
        "--no-fused", action="store_true", help="the torch loss, not the Triton kernels"
    )
    ap.add_argument(
        "--phases-compile",
        metavar="MODE",
        help="with --phases: profile the compiled tracker in this torch.compile mode",
    )
    args = ap.parse_args()
    model = SceneModel.load(args.model, args.device)
    if args.phases:
        backend = "gsplat" if args.device == "cuda" else "torch"
        phase_breakdown(
            model,
            backend,
            args.frames,
            args.width,
            args.iterations,
            args.phases_compile,
            not args.no_fused,
        )
        return
    backends = ([] if args.skip_torch else ["torch"]) + (
        ["gsplat"] if args.device == "cuda" else []
    )
    rows = [
        run(model, b, args.frames, args.width, args.iterations, fused=not args.no_fused)
        for b in backends
    ]
    if args.compile and args.device == "cuda":
        for mode in ("default", "reduce-overhead"):
            try:
                rows.append(
                    run(model, "gsplat", args.frames, args.width, args.iterations, compile=mode)
                )
            except Exception as exc:  # e.g. no triton for inductor on this machine
                print(f"compiled run ({mode}) failed: {type(exc).__name__}: {str(exc)[:400]}")
    name = torch.cuda.get_device_name() if args.device == "cuda" else "cpu"
    print(f"device {name}; {args.frames} frames, width {args.width}, {args.iterations} iterations")
    for r in rows:
        print(
            f"{r['backend']:>16}: {r['objects']} objects, {r['gaussians']} Gaussians, "
            f"{r['step_ms']:.1f} ms/frame = {r['hz']:.1f} Hz, mean error {r['trans_err_mm']:.1f} mm"
            f" (loss {r['loss']})"
        )
    by = {r["backend"]: r for r in rows}
    eager = by.get("gsplat")
    if eager and "torch" in by:
        print(f"gsplat / torch speed: {by['torch']['step_ms'] / eager['step_ms']:.1f}x")
    for r in rows:
        if eager and r["backend"].startswith("gsplat + "):
            print(f"{r['backend']} / eager gsplat speed: {eager['step_ms'] / r['step_ms']:.2f}x")


if __name__ == "__main__":
    main()

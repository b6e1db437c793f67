"""Count the tensor operations of a tracker step outside the rasteriser, on any device.

On a GPU a tracking step is bound by kernel launches, not by arithmetic (H200 profile:
42 ms of GPU work against 589 ms of host time over five steps), and each non-view
tensor op, forward or backward, is about one launch. This counts them per phase of a
step on the CPU, so an op-trimming change can be judged without a GPU; the
rasteriser is left out (gsplat's own kernels are a fixed number per call, the torch
rasteriser's many more), its calls are counted instead.

    python bench/op_count.py MODEL_DIR [--frames 6] [--iterations 8]
"""

from __future__ import annotations

import argparse
import math
from collections import Counter
from contextlib import contextmanager

import numpy as np
import torch
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_leaves
from tracking_gpu import look_at, phases, synthetic_obs

import pogs_bt.perception.tracking.pose_fit as pose_fit_module
from pogs_bt.geometry import rot_z
from pogs_bt.perception.scene_model import SceneModel
from pogs_bt.perception.splat.rasterize import Render
from pogs_bt.perception.tracking.tracker import Tracker, TrackerConfig

SMALL = 64  # elements: an op on tensors no larger works on the objects' poses


class OpCounter(TorchDispatchMode):
    """Counts non-view aten ops dispatched while active (autograd's backward included),
    under the current phase's name; ``paused()`` runs ops without counting them.

    Ops whose tensors all have at most ``SMALL`` elements are counted apart (phase
    ``+small``): they work on the objects' poses (a few numbers), which the tracker keeps
    on the host, so on a GPU they launch no kernel; on the CPU both kinds run here.
    """

    def __init__(self) -> None:
        super().__init__()
        self.counts: Counter[str] = Counter()
        self.by_op: Counter[str] = Counter()
        self.phase = "other"
        self._paused = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        out = func(*args, **(kwargs or {}))
        if not self._paused and not func.is_view:
            sizes = [t.numel() for t in tree_leaves((args, kwargs, out)) if torch.is_tensor(t)]
            small = max(sizes, default=0) <= SMALL
            self.counts[self.phase + (" small" if small else "")] += 1
            self.by_op[str(func) + (" (small)" if small else "")] += 1
        return out

    @contextmanager
    def paused(self):
        self._paused += 1
        try:
            yield
        finally:
            self._paused -= 1


def opaque_rasterizer(counter: OpCounter, real, calls: Counter):
    """``real`` (the rasteriser) wrapped so that its ops, both ways, go uncounted."""

    class Opaque(torch.autograd.Function):
        @staticmethod
        def forward(ctx, means, quats, kw):
            with counter.paused(), torch.enable_grad():
                m = means.detach().requires_grad_(means.requires_grad)
                q = quats.detach().requires_grad_(quats.requires_grad)
                out = real(m, q, *kw["args"], **kw["kwargs"])
            ctx.inputs, ctx.outputs = (m, q), (out.features, out.alpha, out.depth_acc)
            return out.features.detach(), out.alpha.detach(), out.depth_acc.detach()

        @staticmethod
        def backward(ctx, *grads):
            with counter.paused():
                pairs = [(o, g) for o, g in zip(ctx.outputs, grads, strict=True) if g is not None]
                wanted = [x for x in ctx.inputs if x.requires_grad]
                got = iter(
                    torch.autograd.grad(
                        [o for o, _ in pairs], wanted, [g for _, g in pairs], allow_unused=True
                    )
                )
                gm, gq = (next(got) if x.requires_grad else None for x in ctx.inputs)
            return gm, gq, None

    def rasterize(means, quats, *args, **kwargs):
        calls["rasterize"] += 1
        f, a, d = Opaque.apply(means, quats, {"args": args, "kwargs": kwargs})
        return Render(rgb=None, features=f, depth=None, alpha=a, info={}, depth_acc=d)

    return rasterize


def opaque_placements(counter: OpCounter, real, calls: Counter):
    """``rasterize_placements`` (the batched rasteriser the assessment uses, without
    gradients) with its ops uncounted."""

    def rasterize_placements(*args, **kwargs):
        calls["rasterize"] += 1
        with counter.paused():
            return real(*args, **kwargs)

    return rasterize_placements


def count(model_dir: str, frames: int, iterations: int, width: int) -> None:
    model = SceneModel.load(model_dir, "cpu")
    counter = OpCounter()
    calls: Counter[str] = Counter()
    pose_fit_module.rasterize = opaque_rasterizer(counter, pose_fit_module.rasterize, calls)
    pose_fit_module.rasterize_placements = opaque_placements(
        counter, pose_fit_module.rasterize_placements, calls
    )
    tracker = Tracker(model, TrackerConfig(iterations=iterations, width=width, backend="torch"))
    for owner, name in phases(tracker):  # a phase inside another counts as the outer one
        fn = getattr(owner, name)

        def phased(*a, _fn=fn, _name=name, **kw):
            outer = counter.phase
            counter.phase = _name if outer == "other" else outer
            try:
                return _fn(*a, **kw)
            finally:
                counter.phase = outer

        setattr(owner, name, phased)
    T_cam = look_at(np.array([-1.25, 0.0, 0.6]), np.array([-0.55, 0.0, 0.0]))
    true = [t.T_world_obj.copy() for t in tracker.tracks]
    for k in range(frames + 1):
        for T in true:  # the motion bench/tracking_gpu.py times
            T[:3, :3] = rot_z(math.radians(1.0)) @ T[:3, :3]
            T[:3, 3] += [0.004, 0.002, 0.0]
        obs = synthetic_obs(tracker, true, T_cam, width, 0.2 * k)
        if k == 0:  # the first step fills caches (the background render)
            tracker.step(obs)
            continue
        counter.counts.clear()
        calls.clear()
        with counter:
            tracker.step(obs)
        per = dict(counter.counts)
        large = sum(n for p, n in per.items() if not p.endswith(" small"))
        print(
            f"step {k}: {large} image- or Gaussian-sized ops outside the rasteriser "
            f"(+{sum(per.values()) - large} object-sized), "
            f"{calls['rasterize']} rasteriser calls; "
            + ", ".join(f"{n} {c}" for n, c in sorted(per.items(), key=lambda x: -x[1]))
        )
    print(f"the most frequent ops over the {frames} counted steps:")
    for op, c in counter.by_op.most_common(25):
        print(f"  {c:6d}  {op}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("model")
    ap.add_argument("--frames", type=int, default=6)
    ap.add_argument("--iterations", type=int, default=8)
    ap.add_argument("--width", type=int, default=320)
    args = ap.parse_args()
    torch.set_num_threads(1)
    count(args.model, args.frames, args.iterations, args.width)


if __name__ == "__main__":
    main()

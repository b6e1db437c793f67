"""Tracking over time: tracked vs true position and yaw for every object, losses marked."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from pogs_bt.geometry import yaw_of


def tracking_plot(history: list[Any], path: str | Path) -> Path:
    """``history``: records with t, name, T_world_obj, state and optional T_true."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = sorted({h.name for h in history})
    fig, axes = plt.subplots(len(names), 4, figsize=(15, 2.6 * len(names)), squeeze=False)
    for row, name in enumerate(names):
        recs = [h for h in history if h.name == name]
        t = np.array([h.t for h in recs])
        est = np.array([h.T_world_obj for h in recs])
        truth = [getattr(h, "T_true", None) for h in recs]
        has_truth = all(x is not None for x in truth)
        tru = np.array(truth) if has_truth else None
        lost = np.array([h.state == "lost" for h in recs])
        series = [
            ("x (m)", est[:, 0, 3], tru[:, 0, 3] if has_truth else None),
            ("y (m)", est[:, 1, 3], tru[:, 1, 3] if has_truth else None),
            ("z (m)", est[:, 2, 3], tru[:, 2, 3] if has_truth else None),
            (
                "yaw (deg)",
                np.unwrap(np.radians([math.degrees(yaw_of(T)) for T in est])) * 180 / math.pi,
                np.unwrap(np.radians([math.degrees(yaw_of(T)) for T in tru])) * 180 / math.pi
                if has_truth
                else None,
            ),
        ]
        for col, (label, e, tr) in enumerate(series):
            ax = axes[row][col]
            if tr is not None:
                ax.plot(t, tr, color="black", lw=1.5, label="true")
            ax.plot(t, e, color="tab:blue", lw=1.0, label="tracked")
            if lost.any():
                ax.scatter(t[lost], e[lost], color="tab:red", s=8, label="lost", zorder=3)
            ax.set_title(f"{name}: {label}", fontsize=9)
            ax.tick_params(labelsize=7)
            if row == 0 and col == 0:
                ax.legend(fontsize=7)
        axes[row][0].set_ylabel("value")
    for ax in axes[-1]:
        ax.set_xlabel("t (s)", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=80)
    plt.close(fig)
    return path


def tracking_errors(history: list[Any]) -> dict[str, Any]:
    """Per object and overall: mean translation (cm) / rotation (deg) error against truth,
    fraction within 2 cm and 10 deg, losses."""
    from pogs_bt.geometry import pose_error

    per: dict[str, dict[str, float]] = {}
    all_t, all_r = [], []
    for name in sorted({h.name for h in history}):
        recs = [h for h in history if h.name == name and getattr(h, "T_true", None) is not None]
        if not recs:
            continue
        errs = [pose_error(np.asarray(h.T_world_obj), np.asarray(h.T_true)) for h in recs]
        et = np.array([e[0] for e in errs]) * 100
        er = np.degrees([e[1] for e in errs])
        all_t += list(et)
        all_r += list(er)
        per[name] = {
            "trans_cm": round(float(et.mean()), 3),
            "rot_deg": round(float(er.mean()), 3),
            "within_2cm_10deg": round(float(((et < 2) & (er < 10)).mean()), 3),
            "frames": len(recs),
            "lost_frames": sum(h.state == "lost" for h in recs),
        }
    overall = {}
    if all_t:
        t, r = np.array(all_t), np.array(all_r)
        overall = {
            "trans_cm": round(float(t.mean()), 3),
            "rot_deg": round(float(r.mean()), 3),
            "within_2cm_10deg": round(float(((t < 2) & (r < 10)).mean()), 3),
        }
    return {"per_object": per, "overall": overall}

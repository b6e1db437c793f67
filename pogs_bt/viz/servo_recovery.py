"""Recovery after each perturbation of a servo run (the paper's Table II).

A servo run records its tip error over time (tracked, and in simulation also true); the
human behaviours record when they perturbed and how. A perturbation counts as recovered
when, before the next one (or the end of servoing), the tip is back within tolerance
and stays there for ``hold_s``; its recovery time runs from the start of the
perturbation. A perturbation too small to push the tip out is recovered at once.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def recoveries(
    series: list[tuple[float, float, float]],
    perturbations: list[dict[str, Any]],
    t_end: float,
    tolerance: float,
    tolerance_deg: float,
    hold_s: float = 0.5,
) -> list[dict[str, Any]]:
    """``series``: (t, tip error m, axis error deg); ``perturbations``: {"t", "kind", ...}.
    Returns one record per perturbation within the series: its fields plus
    ``recovered`` and ``recovery_s`` (None if not recovered)."""
    if not series:
        return []
    t0 = series[0][0]
    perts = sorted((p for p in perturbations if t0 <= p["t"] <= t_end), key=lambda p: p["t"])
    out = []
    for k, p in enumerate(perts):
        t_next = perts[k + 1]["t"] if k + 1 < len(perts) else t_end
        since = None
        t_rec = None
        for t, err, ang in series:
            if t < p["t"] or t > t_next:
                continue
            if err < tolerance and ang < tolerance_deg:
                since = t if since is None else since
                if t - since >= hold_s:
                    t_rec = since
                    break
            else:
                since = None
        out.append(
            {
                **p,
                "recovered": t_rec is not None,
                "recovery_s": None if t_rec is None else round(t_rec - p["t"], 3),
            }
        )
    return out


def kind_of(p: dict[str, Any]) -> str:
    """Table rows: turns grouped by size (both directions), target moves by tier."""
    if p.get("kind") == "turn_tool":
        return f"turn {abs(float(p['angle_deg'])):g} deg"
    if p.get("kind") == "move_target":
        return f"move target tier {p.get('tier')}"
    return str(p.get("kind"))


def table(records: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Per perturbation kind: recovered / total and mean recovery time (s)."""
    rows: dict[str, dict[str, Any]] = {}
    for kind in sorted({kind_of(r) for r in records}):
        rs = [r for r in records if kind_of(r) == kind]
        times = [r["recovery_s"] for r in rs if r["recovered"]]
        rows[kind] = {
            "recovered": f"{len(times)}/{len(rs)}",
            "mean_recovery_s": round(float(np.mean(times)), 2) if times else None,
        }
    return rows

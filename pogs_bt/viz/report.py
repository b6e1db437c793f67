"""The paper's tables for a run: resets, pick/place success, placement error, tracking.

:func:`summarise` turns a run's ``metrics.json`` into the table's numbers (written back
into the metrics at the end of every run); :func:`report_text` prints them with a short
timeline of failures and recoveries from ``events.jsonl`` (``pogs-bt report RUN_DIR``).
Tracked errors (what the robot believed) and true errors (simulation only) stay apart.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from pogs_bt.errors import PogsError

TIMELINE_EVENTS = {
    "job_failed": "failed",
    "motion_rejected": "motion rejected",
    "query_failed": "query failed",
    "relocalized": "re-localised",
    "relocalize_failed": "re-localisation failed",
    "tracking_refuted": "grasp found nothing there",
    "grasped": "grasped",
    "placed": "placed",
    "verified": "verified",
    "human_perturb": "human moved objects",
    "human_turn_tool": "human turned the tool",
    "human_move_target": "human moved the target",
    "tracking_started": "tracking started",
}


def _streaks(flags: list[bool]) -> list[int]:
    runs, n = [], 0
    for ok in flags:
        if ok:
            n += 1
        else:
            runs.append(n)
            n = 0
    runs.append(n)
    return runs


def summarise(metrics: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    placements = metrics.get("placements", [])
    grasps = metrics.get("grasps", [])
    if placements or grasps:
        oks = [p["ok"] for p in placements]
        streaks = _streaks(oks)
        tracked = np.array([p["tracked_error_m"] for p in placements], dtype=float) * 100
        true = (
            np.array([p["true_error_m"] for p in placements if "true_error_m" in p], dtype=float)
            * 100
        )
        on_target = [
            p["true_error_on_target_m"] for p in placements if "true_error_on_target_m" in p
        ]
        on_target = np.array(on_target, dtype=float) * 100
        # in simulation, the same streaks judged on where the object truly is on the true
        # target: a placement verify passed on a wrong belief does not count
        judged = [p for p in placements if "true_error_on_target_m" in p]
        true_streaks = _streaks(
            [p["true_error_on_target_m"] <= p.get("tolerance_m", 0.04) for p in judged]
        )
        out["resets"] = {
            "consecutive_max": max(streaks) if placements else 0,
            "consecutive_max_true": max(true_streaks) if judged else None,
            "consecutive_mean": round(float(np.mean(streaks)), 2) if placements else 0.0,
            "pick_success": f"{sum(g['ok'] for g in grasps)}/{len(grasps)}",
            "place_success": f"{sum(oks)}/{len(oks)}",
            "tracked_error_cm": _stats(tracked),
            "true_error_cm": _stats(true) if len(true) else None,
            "true_error_on_target_cm": _stats(on_target) if len(on_target) else None,
            "wrong_object_grasps": sum(g.get("true_object_right") is False for g in grasps),
        }
    servo = [r for run in metrics.get("servo", []) for r in run.get("perturbations", [])]
    if servo:
        from pogs_bt.viz.servo_recovery import table

        out["servo"] = {
            "judged_on": metrics["servo"][0].get("judged_on", "tracked"),
            "per_kind": table(servo),
        }
    tr = metrics.get("tracking")
    if tr and tr.get("truth"):
        out["tracking"] = {
            **tr["truth"].get("overall", {}),
            "losses": sum(tr.get("losses", {}).values()),
            "recoveries": sum(tr.get("recoveries", {}).values()),
            "mean_step_s": tr.get("mean_step_s"),
        }
    sm = metrics.get("scene_model")
    if sm:
        truth = sm.get("truth", {})
        out["scene_model"] = {
            "heldout_psnr": sm.get("heldout_psnr"),
            "rand": truth.get("rand"),
            "query_accuracy": truth.get("query_accuracy"),
            "objects": sm.get("objects"),
        }
    return out


def _stats(x: np.ndarray) -> dict[str, float] | None:
    if len(x) == 0:
        return None
    return {"mean": round(float(x.mean()), 2), "std": round(float(x.std()), 2), "n": len(x)}


def report_text(run_dir: str | Path) -> str:
    run_dir = Path(run_dir)
    path = run_dir / "metrics.json"
    if not path.is_file():
        raise PogsError(f"{run_dir} is not a pogs-bt run directory (no metrics.json)")
    try:
        metrics = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PogsError(f"{path} cannot be read as a run's metrics ({exc})") from None
    if not isinstance(metrics, dict):
        raise PogsError(f"{path} is not a run's metrics (not a JSON object)")
    s = summarise(metrics)
    lines = [
        f"{metrics.get('mission')}: {metrics.get('outcome')} - {metrics.get('message')}",
        f"  {metrics.get('sim_time_s', 0):.1f} s mission time, "
        f"{metrics.get('wall_time_s', 0):.1f} s wall",
    ]
    if "resets" in s:
        r = s["resets"]
        lines += [
            "",
            "object resets (paper Table I)",
            f"  consecutive resets  max {r['consecutive_max']}  mean {r['consecutive_mean']}",
            *(
                [f"                      max {r['consecutive_max_true']} on the truth (simulation)"]
                if r.get("consecutive_max_true") is not None
                else []
            ),
            f"  pick success        {r['pick_success']}",
            f"  place success       {r['place_success']}",
            f"  position error      tracked {_fmt(r['tracked_error_cm'])}",
        ]
        if r["true_error_cm"]:
            lines.append(
                f"                      true    {_fmt(r['true_error_cm'])} "
                "(simulation: from the goal as planned)"
            )
        if r.get("wrong_object_grasps"):
            lines.append(f"  wrong object held   {r['wrong_object_grasps']} grasp(s) (simulation)")
        if r.get("true_error_on_target_cm"):
            lines.append(
                f"                      true    {_fmt(r['true_error_on_target_cm'])} "
                "(simulation: on the true target)"
            )
    if "servo" in s:
        sv = s["servo"]
        lines += ["", f"tool servoing (paper Table II; judged on {sv['judged_on']} errors)"]
        for kind, row in sv["per_kind"].items():
            mean = row["mean_recovery_s"]
            lines.append(
                f"  {kind:22s} recovered {row['recovered']:>7}  "
                f"mean recovery {'-' if mean is None else f'{mean:.2f} s'}"
            )
    if "tracking" in s:
        t = s["tracking"]
        lines += [
            "",
            "tracking (against the simulator's truth)",
            f"  translation {t.get('trans_cm')} cm  rotation {t.get('rot_deg')} deg  "
            f"within 2 cm/10 deg {t.get('within_2cm_10deg')}",
            f"  losses {t['losses']}  recoveries {t['recoveries']}  step {t['mean_step_s']} s",
        ]
    if "scene_model" in s:
        m = s["scene_model"]
        lines += [
            "",
            "scene model",
            f"  held-out PSNR {m['heldout_psnr']}  Rand {m['rand']}  "
            f"query accuracy {m['query_accuracy']}  objects {m['objects']}",
        ]
    sim = metrics.get("simulator") or {}
    if sim.get("held_object_in_table"):
        lines += [
            "",
            f"simulator: a held object went into the table {sim['held_object_in_table']} "
            f"time(s), up to {sim['max_depth_cm']} cm, {sim['seconds']} s in all "
            "(a real robot would have hit it)",
        ]
    events_path = run_dir / "events.jsonl"
    if events_path.is_file():
        lines += ["", "timeline"]
        for line in events_path.read_text(encoding="utf-8").splitlines():
            e = json.loads(line)
            what = TIMELINE_EVENTS.get(e.get("event", ""))
            if what is None:
                continue
            detail = e.get("message") or e.get("reason") or e.get("object") or ""
            lines.append(
                f"  {e.get('t', 0):8.2f} s  {what:22s} {e.get('node', '')}  {detail}"[:160]
            )
    return "\n".join(lines)


def _fmt(st: dict[str, float] | None) -> str:
    return "-" if not st else f"{st['mean']:.2f} +- {st['std']:.2f} cm (n={st['n']})"

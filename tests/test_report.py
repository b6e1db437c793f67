"""The object-reset table of `pogs-bt report`: streaks, rates, tracked and true errors apart."""

from __future__ import annotations

import json

from pogs_bt.viz.report import report_text, summarise


def _metrics():
    placements = [
        {
            "tracked_error_m": 0.01,
            "ok": True,
            "true_error_m": 0.005,
            "true_error_on_target_m": 0.02,
        },
        {
            "tracked_error_m": 0.02,
            "ok": True,
            "true_error_m": 0.015,
            "true_error_on_target_m": 0.045,
        },
        {
            "tracked_error_m": 0.06,
            "ok": False,
            "true_error_m": 0.05,
            "true_error_on_target_m": 0.06,
        },
        {"tracked_error_m": 0.01, "ok": True},  # a real robot: no truth
    ]
    grasps = [{"ok": True}] * 3 + [{"ok": True, "true_object_right": False}, {"ok": False}]
    return {
        "mission": "object_reset",
        "outcome": "failed",
        "message": "m",
        "placements": placements,
        "grasps": grasps,
    }


def test_reset_table_counts_streaks_and_keeps_true_errors_apart():
    r = summarise(_metrics())["resets"]
    assert r["consecutive_max"] == 2 and r["consecutive_mean"] == 1.5
    assert r["pick_success"] == "4/5" and r["place_success"] == "3/4"
    assert abs(r["tracked_error_cm"]["mean"] - 2.5) < 1e-9
    assert abs(r["true_error_cm"]["mean"] - 2.33) < 1e-9  # the three with truth
    assert abs(r["true_error_on_target_cm"]["mean"] - 4.17) < 1e-9
    assert r["consecutive_max_true"] == 1  # the second passed verify, but truly 4.5 cm off


def test_report_prints_both_true_errors(tmp_path):
    (tmp_path / "metrics.json").write_text(json.dumps(_metrics()))
    text = report_text(tmp_path)
    assert "from the goal as planned" in text and "on the true target" in text
    assert "max 2" in text and "max 1 on the truth" in text
    assert "wrong object held   1 grasp(s)" in text

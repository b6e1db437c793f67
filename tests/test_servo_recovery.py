"""Per-perturbation recovery of a servo run, and its table in the report."""

from __future__ import annotations

from pogs_bt.viz.report import summarise
from pogs_bt.viz.servo_recovery import recoveries, table


def _series(spec):
    """spec: (t_from, t_to, error m) pieces at 10 Hz."""
    out = []
    for a, b, e in spec:
        t = a
        while t < b - 1e-9:
            out.append((round(t, 2), e, 1.0))
            t += 0.1
    return out


def test_each_perturbation_is_judged_in_its_own_window():
    series = _series([(0, 2, 0.01), (2, 3.5, 0.08), (3.5, 6, 0.01), (6, 12, 0.09)])
    perts = [
        {"t": 1.0, "kind": "move_target", "tier": 1},  # never left: recovered at once
        {"t": 2.0, "kind": "turn_tool", "angle_deg": 15},  # back at 3.5 s
        {"t": 6.0, "kind": "turn_tool", "angle_deg": -15},  # never back
    ]
    rec = recoveries(series, perts, 12.0, tolerance=0.03, tolerance_deg=5.0)
    assert [r["recovered"] for r in rec] == [True, True, False]
    assert rec[0]["recovery_s"] == 0.0
    assert abs(rec[1]["recovery_s"] - 1.5) < 0.11
    rows = table(rec)
    assert rows["turn 15 deg"] == {"recovered": "1/2", "mean_recovery_s": rec[1]["recovery_s"]}
    assert rows["move target tier 1"]["recovered"] == "1/1"


def test_a_brief_return_inside_is_not_a_recovery():
    series = _series([(0, 1, 0.08), (1, 1.2, 0.01), (1.2, 5, 0.08)])
    rec = recoveries(series, [{"t": 0.0, "kind": "turn_tool", "angle_deg": 30}], 5.0, 0.03, 5.0)
    assert rec[0]["recovered"] is False  # inside for 0.2 s < hold 0.5 s


def test_report_summarises_servo_runs_per_kind():
    metrics = {
        "servo": [
            {
                "judged_on": "true",
                "perturbations": [
                    {
                        "t": 1,
                        "kind": "turn_tool",
                        "angle_deg": 30,
                        "recovered": True,
                        "recovery_s": 0.4,
                    },
                    {
                        "t": 9,
                        "kind": "turn_tool",
                        "angle_deg": -30,
                        "recovered": True,
                        "recovery_s": 0.6,
                    },
                ],
            }
        ]
    }
    s = summarise(metrics)["servo"]
    assert s["judged_on"] == "true"
    assert s["per_kind"]["turn 30 deg"] == {"recovered": "2/2", "mean_recovery_s": 0.5}

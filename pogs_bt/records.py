"""Run records: everything needed to understand a finished run, in one directory.

``mission.resolved.yaml`` (the mission after includes, ${params} and --set),
``tree.json`` (the tree's structure, for pictures of the run), ``ticks.jsonl``
(one line per status change), ``events.jsonl`` (domain events), ``node_stats.json``
and ``metrics.json`` (the outcome plus whatever behaviours measured).
"""

from __future__ import annotations

import datetime as dt
import json
from pathlib import Path
from typing import Any

import yaml

from pogs_bt.executive import Executive, RunResult, StatusChange
from pogs_bt.mission.model import Mission
from pogs_bt.runtime import Runtime, _json_default

TICKS_FILE = "ticks.jsonl"
EVENTS_FILE = "events.jsonl"
METRICS_FILE = "metrics.json"
STATS_FILE = "node_stats.json"
TREE_FILE = "tree.json"
MISSION_FILE = "mission.resolved.yaml"


def default_run_dir(mission: Mission, base: Path = Path("runs")) -> Path:
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    candidate = base / f"{mission.name}-{stamp}"
    n = 1
    while candidate.exists():
        n += 1
        candidate = base / f"{mission.name}-{stamp}-{n}"
    return candidate


class RunRecorder:
    """Observer of the executive that writes the run directory as the run goes."""

    def __init__(self, run_dir: Path, mission: Mission, runtime: Runtime) -> None:
        self.run_dir = run_dir
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / MISSION_FILE).write_text(
            yaml.safe_dump(mission.resolved, sort_keys=False, allow_unicode=True), encoding="utf-8"
        )
        (run_dir / TREE_FILE).write_text(
            json.dumps(mission.root.to_json(), indent=1), encoding="utf-8"
        )
        self._ticks = (run_dir / TICKS_FILE).open("w", encoding="utf-8")
        runtime.events.open(run_dir / EVENTS_FILE)
        self.runtime = runtime
        self.mission = mission

    def __call__(self, executive: Executive, changes: list[StatusChange]) -> None:
        for c in changes:
            line = {"t": round(c.t, 6), "tick": c.tick, "path": c.path, "old": c.old, "new": c.new}
            if c.feedback:
                line["feedback"] = c.feedback
            self._ticks.write(json.dumps(line) + "\n")
        if changes:
            self._ticks.flush()

    def finish(self, executive: Executive, result: RunResult) -> dict[str, Any]:
        self._ticks.close()
        self.runtime.events.close()
        stats = {path: s.as_dict() for path, s in executive.stats.items()}
        (self.run_dir / STATS_FILE).write_text(json.dumps(stats, indent=1), encoding="utf-8")
        metrics = {
            "mission": self.mission.name,
            "outcome": result.outcome.value,
            "message": result.message,
            "failed_node": result.failed_node,
            "ticks": result.ticks,
            "sim_time_s": round(result.sim_time_s, 6),
            "wall_time_s": round(result.wall_time_s, 3),
            **self.runtime.metrics,
        }
        from pogs_bt.viz.report import summarise

        summary = summarise(metrics)
        if summary:
            metrics["summary"] = summary
        (self.run_dir / METRICS_FILE).write_text(
            json.dumps(metrics, indent=1, default=_json_default), encoding="utf-8"
        )
        return metrics


def read_ticks(run_dir: Path) -> list[dict[str, Any]]:
    path = run_dir / TICKS_FILE
    return [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line]


def statuses_at(run_dir: Path, t: float | None) -> tuple[dict[str, str], dict[str, str]]:
    """Each node's status and feedback as recorded at time ``t`` (the end when None)."""
    status: dict[str, str] = {}
    feedback: dict[str, str] = {}
    for line in read_ticks(run_dir):
        if t is not None and line["t"] > t + 1e-9:
            break
        status[line["path"]] = line["new"]
        feedback[line["path"]] = line.get("feedback", "")
    return status, feedback

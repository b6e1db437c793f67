"""Run records: everything needed to understand a finished run, in one directory.

``mission.resolved.yaml`` (the mission after includes, ${params} and --set),
``tree.json`` (the tree's structure, for pictures of the run), ``ticks.jsonl``
(one line per status change), ``events.jsonl`` (domain events), ``node_stats.json``
and ``metrics.json`` (the outcome plus whatever behaviours measured). All JSON is
strict (no NaN). ``metrics.json`` and ``node_stats.json`` are replaced atomically every
few seconds while the run goes (``outcome: running``), so a run that is killed keeps
them; the mission and the tree are written before the world is set up, so a run
stopped during start-up leaves a record saying so.

Run directories are never shared: each is created exclusively, named after the
mission's slug, the time and a random suffix.
"""

from __future__ import annotations

import datetime as dt
import json
import secrets
import shutil
import time
from pathlib import Path
from typing import Any

import yaml

from pogs_bt import strict_json
from pogs_bt.errors import PogsError
from pogs_bt.executive import Executive, RunResult, StatusChange
from pogs_bt.mission.model import Mission
from pogs_bt.runtime import Runtime

TICKS_FILE = "ticks.jsonl"
EVENTS_FILE = "events.jsonl"
METRICS_FILE = "metrics.json"
STATS_FILE = "node_stats.json"
TREE_FILE = "tree.json"
MISSION_FILE = "mission.resolved.yaml"
RUN_MARKER = ".pogs-bt-run"  # written first into every run directory: only pogs-bt writes it


class RunDirError(PogsError):
    """A run directory that cannot be used (a file, a non-empty folder, no permission)."""


def default_run_dir(mission: Mission, base: Path = Path("runs")) -> Path:
    """A new, empty run directory ``base/<slug>-<time>-<random>``, created here (never
    one that exists: two runs started in the same second get different ones)."""
    stamp = dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    for _ in range(20):
        candidate = base / f"{mission.slug}-{stamp}-{secrets.token_hex(3)}"
        try:
            candidate.mkdir(parents=True, exist_ok=False)
        except FileExistsError:
            continue
        except OSError as exc:
            raise RunDirError(
                f"cannot create the run directory {candidate}: {exc.strerror}"
            ) from None
        return candidate
    raise RunDirError(f"could not create a new run directory under {base}")


def is_run_dir(path: Path) -> bool:
    """Whether ``path`` is a run directory pogs-bt made (it holds the run marker)."""
    return (path / RUN_MARKER).is_file()


def prepare_out_dir(path: Path, overwrite: bool = False) -> Path:
    """``--out``: a new or empty directory; a previous run's directory only with
    ``overwrite`` (its contents are removed first); anything else is refused."""
    try:
        if path.is_symlink() or (path.exists() and not path.is_dir()):
            raise RunDirError(f"--out {path} is not a directory")
        if path.is_dir() and any(path.iterdir()):
            if not overwrite:
                raise RunDirError(
                    f"--out {path} is not empty; give a new or empty directory, or "
                    "--overwrite to replace a previous run's records there"
                )
            if not is_run_dir(path):
                raise RunDirError(
                    f"--out {path} is not a pogs-bt run directory (no {RUN_MARKER}); "
                    "--overwrite only replaces a previous run's records"
                )
            for child in path.iterdir():
                if child.is_dir() and not child.is_symlink():
                    shutil.rmtree(child)
                else:
                    child.unlink()
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise RunDirError(f"--out {path}: {exc.strerror or exc}") from None
    return path


class RunRecorder:
    """Writes the run directory as the run goes; observer of the executive.

    Made before the world (it records the mission and the tree at once), attached to
    the runtime once there is one, then called after every tick."""

    def __init__(self, run_dir: Path, mission: Mission, snapshot_s: float = 5.0) -> None:
        self.run_dir = run_dir
        self.mission = mission
        self.snapshot_s = snapshot_s  # wall s between refreshes of metrics and node stats
        run_dir.mkdir(parents=True, exist_ok=True)
        started = dt.datetime.now().isoformat(timespec="seconds")
        (run_dir / RUN_MARKER).write_text(
            f"a pogs-bt run of '{mission.name}', {started}\n", encoding="utf-8"
        )
        (run_dir / MISSION_FILE).write_text(
            yaml.safe_dump(_yaml_safe(mission.resolved), sort_keys=False, allow_unicode=True),
            encoding="utf-8",
        )
        (run_dir / TREE_FILE).write_text(
            strict_json.dumps(mission.root.to_json(), indent=1), encoding="utf-8"
        )
        self.runtime: Runtime | None = None
        self._ticks = None
        self._last_snapshot = 0.0
        self._write_metrics({"outcome": "starting", "message": "setting up the world"})

    def attach(self, runtime: Runtime) -> None:
        """Start the tick and event logs of the run of ``runtime``."""
        self.runtime = runtime
        self._ticks = (self.run_dir / TICKS_FILE).open("w", encoding="utf-8")
        runtime.events.open(self.run_dir / EVENTS_FILE)

    def __call__(self, executive: Executive, changes: list[StatusChange]) -> None:
        if self._ticks is not None:
            for c in changes:
                line = {
                    "t": round(c.t, 6),
                    "tick": c.tick,
                    "path": c.path,
                    "old": c.old,
                    "new": c.new,
                }
                if c.feedback:
                    line["feedback"] = c.feedback
                self._ticks.write(strict_json.dumps(line) + "\n")
            if changes:
                self._ticks.flush()
        now = time.monotonic()
        if now - self._last_snapshot >= self.snapshot_s:
            self._last_snapshot = now
            self.snapshot(executive)

    def snapshot(self, executive: Executive) -> None:
        """Replace metrics.json (``outcome: running``) and node_stats.json with the run
        so far."""
        self._write_stats(executive)
        self._write_metrics(
            {
                "outcome": "running",
                "message": "the run is going (or was killed: this is its last snapshot)",
                "ticks": executive.tick_count,
                "sim_time_s": round(executive.runtime.clock.now(), 6),
            }
        )

    def abandon(self, message: str, outcome: str = "cancelled") -> dict[str, Any]:
        """Close the records of a run that ended before its first tick (stopped or
        failed during start-up)."""
        self._close_logs()
        return self._write_metrics({"outcome": outcome, "message": message, "ticks": 0})

    def end_early(self, executive: Executive, message: str, outcome: str) -> dict[str, Any]:
        """Close the records of a run that ended without a result (see
        :func:`pogs_bt.runner.execute`), keeping what it did so far."""
        self._close_logs()
        self._write_stats(executive)
        return self._write_metrics(
            {
                "outcome": outcome,
                "message": message,
                "ticks": executive.tick_count,
                "sim_time_s": round(executive.runtime.clock.now(), 6),
            }
        )

    def finish(self, executive: Executive, result: RunResult) -> dict[str, Any]:
        self._close_logs()
        self._write_stats(executive)
        metrics = {
            "outcome": result.outcome.value,
            "message": result.message,
            "failed_node": result.failed_node,
            "ticks": result.ticks,
            "sim_time_s": round(result.sim_time_s, 6),
            "wall_time_s": round(result.wall_time_s, 3),
        }
        from pogs_bt.viz.report import summarise

        measured = dict(self.runtime.metrics) if self.runtime is not None else {}
        summary = summarise({"mission": self.mission.name, **metrics, **measured})
        return self._write_metrics({**metrics, "summary": summary} if summary else metrics)

    # --- writing ---------------------------------------------------------------------
    def _close_logs(self) -> None:
        if self._ticks is not None:
            self._ticks.close()
            self._ticks = None
        if self.runtime is not None:
            self.runtime.events.close()

    def _write_stats(self, executive: Executive) -> None:
        stats = {path: s.as_dict() for path, s in executive.stats.items()}
        strict_json.write_atomic(self.run_dir / STATS_FILE, strict_json.dumps(stats, indent=1))

    def _write_metrics(self, head: dict[str, Any]) -> dict[str, Any]:
        metrics = {"mission": self.mission.name, **head, **self._runtime_metrics()}
        if "summary" in head:  # the summary is computed from the rest: keep it last
            metrics["summary"] = head["summary"]
        metrics = strict_json.plain(metrics)
        strict_json.write_atomic(self.run_dir / METRICS_FILE, json.dumps(metrics, indent=1))
        return metrics

    def _runtime_metrics(self) -> dict[str, Any]:
        """A copy of what behaviours measured; job threads may be adding to it."""
        if self.runtime is None:
            return {}
        for _ in range(5):
            try:
                return strict_json.plain(dict(self.runtime.metrics))
            except RuntimeError:  # changed size while being copied: try again
                continue
        return {}


def _yaml_safe(value: Any) -> Any:
    """Plain data ``yaml.safe_dump`` can write."""
    if isinstance(value, dict):
        return {
            str(k) if not isinstance(k, int | float | bool) else k: _yaml_safe(v)
            for k, v in value.items()
        }
    if isinstance(value, list | tuple):
        return [_yaml_safe(v) for v in value]
    if isinstance(value, str | int | float | bool) or value is None:
        return value
    return str(value)


def read_ticks(run_dir: Path) -> list[dict[str, Any]]:
    """The tick log; a last line cut short by a killed run, and lines that are not
    status changes, are left out."""
    path = run_dir / TICKS_FILE
    if not path.is_file():
        return []
    lines = []
    for line in path.read_text(encoding="utf-8", errors="replace").splitlines():
        if not line:
            continue
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            break
        if (
            isinstance(entry, dict)
            and isinstance(entry.get("path"), str)
            and isinstance(entry.get("new"), str)
            and isinstance(entry.get("t"), int | float)
        ):
            lines.append(entry)
    return lines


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

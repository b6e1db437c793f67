"""Run records survive what ends a run early: a kill, a signal during start-up; they are
strict JSON, and no two runs share a directory."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from pogs_bt.mission import load
from pogs_bt.records import default_run_dir
from pogs_bt.runner import execute, prepare, run_mission

SUPPORT = Path(__file__).resolve().parent / "support"


def strict(text: str):
    """json.loads that refuses NaN and Infinity, as other tools do."""

    def refuse(name: str):
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def start(mission: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pogs_bt.cli",
            "run",
            str(mission),
            "--out",
            str(out),
            "--plugin",
            "slow_jobs",
        ],
        env={**os.environ, "PYTHONPATH": str(SUPPORT)},
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )


def wait_for(path: Path, proc: subprocess.Popen, seconds: float = 30.0) -> None:
    deadline = time.monotonic() + seconds
    while not path.exists():
        if proc.poll() is not None:
            pytest.fail(f"exited {proc.returncode} early: {proc.stderr.read().decode()}")
        assert time.monotonic() < deadline, "never started"
        time.sleep(0.02)


def test_a_killed_run_keeps_its_metrics_and_node_stats(tmp_path):
    started, marker = tmp_path / "started", tmp_path / "cancelled"
    mission = tmp_path / "m.yaml"
    mission.write_text(
        f"""
mission: killed
world: {{backend: empty, clock: wall}}
executive: {{rate_hz: 20, snapshot_s: 0.2}}
tree:
  spin_until_cancelled: {{name: spin, marker: "{marker}", started: "{started}"}}
"""
    )
    proc = start(mission, tmp_path / "run")
    wait_for(started, proc)
    time.sleep(0.8)  # a few snapshots
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    metrics = strict((tmp_path / "run/metrics.json").read_text())
    assert metrics["outcome"] == "running" and metrics["ticks"] >= 2
    stats = strict((tmp_path / "run/node_stats.json").read_text())
    assert stats["spin"]["ticks"] >= 2
    assert not list((tmp_path / "run").glob(".*.tmp"))  # replaced whole, never half written


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_during_start_up_exits_130_and_the_records_say_so(tmp_path, signum):
    started = tmp_path / "started"
    mission = tmp_path / "m.yaml"
    mission.write_text(
        f"mission: slow\nworld: {{backend: slow_start, started: '{started}'}}\ntree: succeed\n"
    )
    proc = start(mission, tmp_path / "run")
    wait_for(started, proc)
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err.decode()
    assert "Traceback" not in err.decode()
    metrics = strict((tmp_path / "run/metrics.json").read_text())
    assert metrics["outcome"] == "cancelled"
    assert f"interrupted by {signal.Signals(signum).name} during start-up" in metrics["message"]
    assert (tmp_path / "run/mission.resolved.yaml").is_file()
    assert (tmp_path / "run/tree.json").is_file()


def test_records_are_strict_json_even_when_a_measure_is_not_finite(write):
    path = write("m.yaml", "mission: nan\nworld: {backend: empty}\ntree: succeed\n")
    out = path.parent / "run"
    run = prepare(load(path), out)
    run.runtime.metrics["mean_of_nothing"] = math.nan
    run.runtime.metrics["worst"] = [1.0, math.inf]
    run.runtime.events.emit("measured", value=math.nan)
    execute(run)
    metrics = strict((out / "metrics.json").read_text())
    assert metrics["mean_of_nothing"] is None and metrics["worst"] == [1.0, None]
    strict((out / "tree.json").read_text())
    for line in (out / "events.jsonl").read_text().splitlines():
        strict(line)


def test_two_runs_started_in_the_same_second_never_share_a_directory(write, tmp_path):
    mission = load(write("m.yaml", "mission: twin\nworld: {backend: empty}\ntree: succeed\n"))
    dirs = [default_run_dir(mission, tmp_path / "runs") for _ in range(20)]
    assert len(set(dirs)) == 20
    assert all(d.is_dir() and not any(d.iterdir()) for d in dirs)


def test_a_run_dir_is_named_after_the_mission_and_stays_under_runs(write, tmp_path):
    mission = load(
        write("m.yaml", "mission: '../../up and away'\nworld: {backend: empty}\ntree: succeed\n")
    )
    run_dir = default_run_dir(mission, tmp_path / "runs")
    assert run_dir.parent == tmp_path / "runs"
    assert run_dir.name.startswith("up-and-away-")


def test_max_wall_s_ends_a_simulated_run_that_computes_forever(write, tmp_path):
    path = write(
        "m.yaml",
        f"""
mission: forever
world: {{backend: empty}}
executive: {{max_wall_s: 0.5}}
tree:
  spin_until_cancelled: {{marker: "{tmp_path / "cancelled"}"}}
""",
    )
    t0 = time.monotonic()
    result, run = run_mission(path, record=False, plugin_modules=["slow_jobs"])
    assert result.exit_code == 1 and "max_wall_s=0.5" in result.message
    assert time.monotonic() - t0 < 10
    assert run.runtime.clock.now() == 0.0  # simulated time held still: only wall time ran out
    assert (tmp_path / "cancelled").exists()

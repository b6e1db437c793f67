"""Executive: ticking, lockstep sim time, halting on signals, errors named by node path."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from pogs_bt.runner import run_mission

SUPPORT = Path(__file__).resolve().parent / "support"


def test_exception_in_behaviour_names_node_path_and_halts(write):
    path = write(
        "m.yaml",
        """
mission: crash
world: {backend: empty}
plugins: [slow_jobs]
tree:
  parallel:
    name: main
    children:
      - wait: {name: long, duration: 10}
      - sequence:
          name: work
          children: [{crash: {name: boom}}]
""",
    )
    result, run_ = run_mission(path, out=path.parent / "run", plugin_modules=["slow_jobs"])
    assert result.exit_code == 1
    assert result.failed_node == "main/work/boom"
    assert "ZeroDivisionError" in result.message and result.message.startswith("main/work/boom")
    # the tree was halted: the long wait went RUNNING -> INVALID
    assert run_.executive.stats["main/long"].halts == 1
    assert (
        json.loads((path.parent / "run/metrics.json").read_text())["failed_node"]
        == "main/work/boom"
    )


def test_sim_time_holds_still_while_compute_runs(write):
    path = write(
        "m.yaml",
        """
mission: lockstep
world: {backend: empty}
executive: {rate_hz: 10}
plugins: [slow_jobs]
tree:
  sequence:
    children:
      - train_like: {seconds: 0.4}
      - wait: {duration: 1.0}
""",
    )
    result, run_ = run_mission(path, record=False, plugin_modules=["slow_jobs"])
    assert result.exit_code == 0
    # 0.4 s of wall-clock compute costs no simulated time; only the 1 s wait does.
    assert run_.runtime.clock.now() == pytest.approx(1.1, abs=0.101)
    assert result.wall_time_s >= 0.4


def test_run_records_are_written(write):
    path = write(
        "m.yaml",
        "mission: rec\nworld: {backend: empty}\ntree:\n  sequence:\n    name: main\n"
        "    children: [{wait: {duration: 0.2}}, {log: {message: hi}}]\n",
    )
    out = path.parent / "run"
    result, _ = run_mission(path, out=out)
    assert result.exit_code == 0
    for name in (
        "mission.resolved.yaml",
        "tree.json",
        "ticks.jsonl",
        "events.jsonl",
        "metrics.json",
        "node_stats.json",
    ):
        assert (out / name).is_file(), name
    ticks = [json.loads(line) for line in (out / "ticks.jsonl").read_text().splitlines()]
    assert {"t", "tick", "path", "old", "new"} <= set(ticks[0])
    wait_changes = [(t["old"], t["new"]) for t in ticks if t["path"] == "main/wait"]
    assert wait_changes == [("INVALID", "RUNNING"), ("RUNNING", "SUCCESS")]
    stats = json.loads((out / "node_stats.json").read_text())
    assert stats["main/wait"]["successes"] == 1
    assert stats["main/wait"]["running_s"] == pytest.approx(0.2, abs=0.051)
    events = [json.loads(line) for line in (out / "events.jsonl").read_text().splitlines()]
    assert events[0]["event"] == "log" and events[0]["node"] == "main/log"


def test_max_duration_stops_the_run(write):
    path = write(
        "m.yaml",
        "mission: t\nworld: {backend: empty}\nexecutive: {max_duration_s: 2}\n"
        "tree:\n  wait: {duration: 100}\n",
    )
    result, _ = run_mission(path, record=False)
    assert result.exit_code == 1 and "max_duration_s=2" in result.message


def test_root_failure_reports_deepest_reason(write):
    path = write(
        "m.yaml",
        "mission: t\nworld: {backend: empty}\ntree:\n  sequence:\n    name: main\n"
        "    children: [{fail: {name: nope, message: 'gripper empty'}}]\n",
    )
    result, _ = run_mission(path, record=False)
    assert result.exit_code == 1 and "main/nope: gripper empty" in result.message


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_signal_halts_running_job_within_a_tick_and_exits_130(tmp_path, signum):
    marker, started = tmp_path / "cancelled", tmp_path / "started"
    mission = tmp_path / "m.yaml"
    mission.write_text(
        f"""
mission: halt
world: {{backend: empty, clock: wall}}
executive: {{rate_hz: 20}}
plugins: [slow_jobs]
tree:
  spin_until_cancelled: {{name: spin, marker: "{marker}", started: "{started}"}}
"""
    )
    env = {**os.environ, "PYTHONPATH": str(SUPPORT)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pogs_bt.cli",
            "run",
            str(mission),
            "--out",
            str(tmp_path / "run"),
            "--plugin",
            "slow_jobs",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 30
    while not started.exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert started.exists(), proc.stderr.read().decode() if proc.poll() is not None else "no start"
    sent = time.monotonic()
    proc.send_signal(signum)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err.decode()
    assert marker.exists()
    # One tick is 50 ms at 20 Hz; allow for a loaded CI machine without hiding a real hang.
    assert float(marker.read_text()) - sent < 0.5
    events = [json.loads(x) for x in (tmp_path / "run/events.jsonl").read_text().splitlines()]
    assert any(e["event"] == "job_cancelled" and e["node"] == "spin" for e in events)
    metrics = json.loads((tmp_path / "run/metrics.json").read_text())
    assert metrics["outcome"] == "cancelled"


def test_a_stopped_run_waits_for_a_compute_job_slow_to_stop_and_says_so(tmp_path):
    """A job past the grace is waited for (the process would abort if the interpreter
    exited under a thread in native code) and the wait is logged."""
    marker, started = tmp_path / "cancelled", tmp_path / "started"
    mission = tmp_path / "m.yaml"
    mission.write_text(
        f"""
mission: slow_stop
world: {{backend: empty, clock: wall}}
executive: {{rate_hz: 20, cancel_grace_s: 0.2}}
plugins: [slow_jobs]
tree:
  spin_until_cancelled: {{name: spin, marker: "{marker}", started: "{started}", linger_s: 1.0}}
"""
    )
    env = {**os.environ, "PYTHONPATH": str(SUPPORT)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pogs_bt.cli",
            "run",
            str(mission),
            "--out",
            str(tmp_path / "run"),
            "--plugin",
            "slow_jobs",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 30
    while not started.exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert started.exists(), proc.stderr.read().decode() if proc.poll() is not None else "no start"
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=30)
    text = err.decode()
    assert proc.returncode == 130, text
    assert (tmp_path / "cancelled.done").exists()  # the job ran to its end before the exit
    assert "waiting for 'spin' to stop" in text
    assert "terminate called" not in text


def test_a_second_interrupt_leaves_the_wait_for_a_slow_job_and_the_records_say_so(tmp_path):
    marker, started = tmp_path / "cancelled", tmp_path / "started"
    mission = tmp_path / "m.yaml"
    mission.write_text(
        f"""
mission: impatient
world: {{backend: empty, clock: wall}}
executive: {{rate_hz: 20, cancel_grace_s: 0.2}}
tree:
  spin_until_cancelled: {{name: spin, marker: "{marker}", started: "{started}", linger_s: 60}}
"""
    )
    env = {**os.environ, "PYTHONPATH": str(SUPPORT)}
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "pogs_bt.cli",
            "run",
            str(mission),
            "--out",
            str(tmp_path / "run"),
            "--plugin",
            "slow_jobs",
        ],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    deadline = time.monotonic() + 30
    while not started.exists() and time.monotonic() < deadline:
        time.sleep(0.02)
    assert started.exists()
    proc.send_signal(signal.SIGINT)
    while not marker.exists() and time.monotonic() < deadline:  # cancelled, now lingering
        time.sleep(0.02)
    time.sleep(0.5)  # past the grace: waiting
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=20)  # not the job's 60 s
    assert proc.returncode == 130, err.decode()
    metrics = json.loads((tmp_path / "run/metrics.json").read_text())
    assert metrics["outcome"] == "cancelled" and metrics["ticks"] >= 1


def test_cancel_all_returns_the_jobs_still_running():
    from pogs_bt.jobs import JobContext, JobTracker, ThreadJob

    release = threading.Event()

    def slow(ctx: JobContext) -> None:
        release.wait(5.0)

    jobs = JobTracker()
    job = ThreadJob("slow", slow)
    jobs.add(job)
    job.start()
    assert jobs.cancel_all(join_timeout=0.05) == [job]
    release.set()
    assert job.join(5.0)
    assert jobs.cancel_all(join_timeout=0.05) == []


def test_the_resolved_mission_record_has_parameters_substituted(write):
    """``mission.resolved.yaml`` is the mission as it ran: ${params} and --set applied in
    the sections and the tree (a replay reads the world's scene from it)."""
    import yaml

    path = write(
        "m.yaml",
        "mission: rec\nparams: {d: 0.1, msg: hello, world: empty}\n"
        "world: {backend: '${world}'}\n"
        "tree:\n  sequence:\n    name: main\n"
        "    children: [{wait: {duration: '${d}'}}, {log: {message: '${msg}'}}]\n",
    )
    out = path.parent / "run"
    result, _ = run_mission(path, out=out, overrides=["msg=bye"])
    assert result.exit_code == 0
    doc = yaml.safe_load((out / "mission.resolved.yaml").read_text())
    assert doc["params"] == {"d": 0.1, "msg": "bye", "world": "empty"}
    assert "${" not in yaml.safe_dump(doc)
    assert doc["world"]["backend"] == "empty"
    children = doc["tree"]["sequence"]["children"]
    assert children[1]["log"]["message"] == "bye"

"""Record a simulated tracking run, replay it through the replay world: the tracker,
fed the recorded frames and joints at the same times, gives the same poses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from pogs_bt.clock import SimClock
from pogs_bt.errors import PogsError
from pogs_bt.mission import load
from pogs_bt.motion.config import RobotSettings
from pogs_bt.runner import execute, prepare
from pogs_bt.sim.oracle_model import oracle_model
from pogs_bt.sim.world import SimSettings, SimWorld

WATCH_S = 9.0


def _write(folder: Path, name: str, world: str, middle: list[str]) -> Path:
    """A mission: load the model, track, ``middle`` (lines of the sequence's children,
    indented as its items), stop tracking."""
    lines = [
        f"mission: {name}",
        f"world: {world}",
        "executive: {rate_hz: 20, max_duration_s: 60}",
        "tree:",
        "  sequence:",
        "    children:",
        f"      - load_model: {{directory: {folder / 'model'}}}",
        "      - track: {rate_hz: 5, iterations: 4}",
        *("      " + line for line in middle),
        "      - track: {action: stop}",
    ]
    path = folder / f"{name}.yaml"
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    """A tracking run in the simulator with the person moving things, recorded; and its
    replay (the same tree with the person's part as a wait)."""
    folder = tmp_path_factory.mktemp("replay")
    world = SimWorld(RobotSettings(), SimClock(), SimSettings(scene="iron_shelf"))
    oracle_model(world).save(folder / "model")
    world.close()
    live = _write(
        folder,
        "live",
        "{backend: sim, scene: iron_shelf, record: true}",
        [
            "- parallel:",
            "    children:",
            "      - human_perturb: {tier: 1}",
            f"      - wait: {{duration: {WATCH_S}}}",
        ],
    )
    result, _ = execute(prepare(load(live), folder / "live_run"))
    assert result.outcome.value == "succeeded", result.message
    again = _write(
        folder,
        "again",
        f"{{backend: replay, recording: {folder / 'live_run' / 'recording'}}}",
        [f"- wait: {{duration: {WATCH_S}}}"],
    )
    result, _ = execute(prepare(load(again), folder / "replay_run"))
    assert result.outcome.value == "succeeded", result.message
    return folder


def _poses(run: Path) -> dict[tuple[float, str], np.ndarray]:
    lines = [json.loads(x) for x in (run / "tracking.jsonl").read_text().splitlines()]
    return {(round(x["t"], 6), x["name"]): np.asarray(x["T_world_obj"]) for x in lines}


def test_a_replayed_recording_gives_the_same_tracked_poses(recorded):
    live, again = _poses(recorded / "live_run"), _poses(recorded / "replay_run")
    assert len(live) > 60 and set(live) == set(again)
    moved = max(
        np.linalg.norm(T[:3, 3] - live[min(k for k in live if k[1] == name)][:3, 3])
        for (t, name), T in live.items()
    )
    assert moved > 0.03  # the person moved something, and tracking followed it
    worst = max(np.linalg.norm(live[k][:3, 3] - again[k][:3, 3]) for k in live)
    turn = max(np.abs(live[k][:3, :3] - again[k][:3, :3]).max() for k in live)
    assert worst < 1e-3 and turn < 1e-3, (worst, turn)
    events = [
        json.loads(x) for x in (recorded / "live_run" / "events.jsonl").read_text().splitlines()
    ]
    (perturb,) = [e for e in events if e["event"] == "human_perturb"]
    assert perturb["until"] < perturb["t"] + WATCH_S  # the person was done within the wait


def test_the_recording_is_the_documented_folder(recorded):
    folder = recorded / "live_run" / "recording"
    manifest = json.loads((folder / "manifest.json").read_text())
    assert manifest["format_version"] == 1 and "static" in manifest["cameras"]
    index = (folder / "cameras" / "static" / "index.jsonl").read_text().splitlines()
    first = json.loads(index[0])
    stem = folder / "cameras" / "static" / first["stem"]
    assert Path(f"{stem}_left.png").is_file() and Path(f"{stem}_depth.npz").is_file()
    lines = [json.loads(x) for x in index]
    for x in [x for x in lines if x.get("self_mask")][:1]:  # the arm in view, where it was
        assert (folder / "cameras" / "static" / f"{x['stem']}_self.png").is_file()
    joints = [json.loads(x) for x in (folder / "joints.jsonl").read_text().splitlines()]
    assert len(joints[0]["q"]) == 6 and "width" in joints[0]


def test_a_replay_refuses_to_move_the_arm_and_validate_says_what_it_lacks(recorded, tmp_path):
    from pogs_bt.devices.replay import ReplayWorld
    from pogs_bt.errors import MissionError

    clock = SimClock()
    world = ReplayWorld(recorded / "live_run" / "recording", clock, RobotSettings())
    camera = world.cameras["static"]
    clock.advance_to(camera.times[-1])
    frame = camera.read(1.0)  # the last recorded frame, as recorded
    assert frame.t == camera.times[-1] and frame.depth is not None
    assert ("self_mask" in frame.extras) == bool(camera.lines[-1]["self_mask"])
    assert world.robot.faults() and not world.robot.state().moving
    with pytest.raises(PogsError, match="does not move the arm"):
        world.robot.execute(None)
    with pytest.raises(PogsError, match="does not move"):
        world.gripper.open()
    path = tmp_path / "m.yaml"
    path.write_text(
        "mission: m\nworld: {backend: replay, recording: rec}\ntree: {human_perturb: {}}\n",
        encoding="utf-8",
    )
    with pytest.raises(MissionError, match="needs the world's human"):
        load(path)

"""Perception faults: consumers refuse stale, black and saturated frames; a camera that
stops is a fault the tree sees; the servo holds still on a stale marker pose."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from pogs_bt.clock import SimClock
from pogs_bt.jobs import JobTracker
from pogs_bt.manipulation.marker_watch import MarkerWatch
from pogs_bt.motion.config import RobotSettings
from pogs_bt.perception.cameras import CameraFault, Intrinsics, StereoFrame
from pogs_bt.perception.frame_checks import (
    BadImage,
    StaleFrame,
    check_fresh,
    check_image,
    frame_age,
    image_fault,
)
from pogs_bt.perception.tracking.service import ServiceSettings, TrackingService
from pogs_bt.runner import run_mission
from pogs_bt.sim.world import SimSettings, SimWorld


def _world(scene="iron_shelf", faults=(), **kw):
    settings = SimSettings(scene=scene, faults=list(faults), **kw)
    return SimWorld(RobotSettings(), SimClock(), settings, seed=0)


def _frame(t: float, rgb: np.ndarray | None = None, camera: str = "static") -> StereoFrame:
    rgb = np.full((36, 64, 3), 128, np.uint8) if rgb is None else rgb
    K = Intrinsics.from_fov(rgb.shape[1], rgb.shape[0], 80.0)
    return StereoFrame(t, rgb, rgb, K, 0.1, np.eye(4), camera=camera)


class _RecordingTracker:
    """Stands in for the tracker: remembers the frames it was given to fit."""

    def __init__(self) -> None:
        self.tracks: list = []
        self.fitted: list[StereoFrame] = []

    def observe(self, frame, depth, t=None, exclude=None):
        self.fitted.append(frame)
        return SimpleNamespace(t=frame.t)

    def start(self, obs):
        return {}

    def step(self, obs, hints=None):
        return None


def _tracking(world, rate_hz: float) -> tuple[TrackingService, _RecordingTracker, list]:
    tracker = _RecordingTracker()
    reports: list[tuple[float, str | None]] = []
    svc = TrackingService(
        tracker,  # type: ignore[arg-type]
        world.cameras["static"],
        JobTracker(),
        world.clock,
        lambda name, record: None,
        ServiceSettings(rate_hz=rate_hz),
    )
    svc.on_camera = lambda camera, fault: reports.append(
        (world.clock.now(), None if fault is None else fault.kind)
    )
    return svc, tracker, reports


def _run(svc: TrackingService, clock: SimClock, times: list[float]) -> None:
    """A tracking step just after each of ``times`` (s), each taken in before the next."""
    for t in times:
        clock.advance_to(t + 1e-4)
        svc.next_due = clock.now()  # due now, whatever its rate
        svc.tick(clock.now())
        svc.job.join()
    svc.next_due = math.inf  # take in the last step, start no other
    svc.tick(clock.now())


def test_a_frame_older_than_a_consumers_limit_is_refused_with_its_age():
    frame = _frame(t=1.0)
    assert frame_age(frame, 1.62) == pytest.approx(0.62)
    assert check_fresh(frame, 1.3, max_age_s=0.5, consumer="tracking") is frame
    with pytest.raises(StaleFrame) as refused:
        check_fresh(frame, 1.62, max_age_s=0.5, consumer="tracking")
    message = str(refused.value)
    assert "camera 'static'" in message and "0.62 s old" in message
    assert "tracking's limit of 0.50 s" in message
    assert isinstance(refused.value, CameraFault) and refused.value.kind == "stale"


def test_black_and_saturated_frames_are_detected_and_a_normal_frame_is_not():
    rng = np.random.default_rng(0)
    # a covered lens through a sensor with read noise (2 levels), and a blinded one
    black = np.clip(rng.normal(0.0, 2.0, (360, 640, 3)), 0, 255).astype(np.uint8)
    saturated = np.full((360, 640, 3), 255, np.uint8)
    assert image_fault(black)[0] == "black"
    assert image_fault(saturated)[0] == "saturated"
    with pytest.raises(BadImage, match="camera 'static': black frame") as refused:
        check_image(_frame(0.0, black))
    assert refused.value.kind == "black"
    # a rendered tabletop, and one four times too dark, are images to use
    world = _world(depth="none", resolution_scale=0.5)
    normal = world.cameras["static"].read().left
    dim = (normal // 4).astype(np.uint8)
    assert image_fault(normal) is None and image_fault(dim) is None
    assert check_image(_frame(0.0, normal)).left is normal


def test_a_frozen_simulated_camera_gives_its_last_frame_then_raises_after_the_timeout():
    world = _world(
        depth="none",
        resolution_scale=0.25,
        faults=[{"kind": "freeze", "camera": "static", "at_s": 0.5}],
    )
    cam, clock = world.cameras["static"], world.clock
    clock.advance_to(0.48)  # frame 7 (at 0.467 s), the last before the freeze
    last = cam.read()
    clock.advance_to(1.2)  # frozen since 0.5 s: latest-only, the same frame, its old time
    assert cam.read() is last and cam.newest_t() == pytest.approx(last.t) and last.t < 0.5
    clock.advance_to(last.t + cam.timeout_s + 0.05)
    with pytest.raises(CameraFault) as fault:
        cam.read()
    assert str(fault.value).startswith("camera 'static': no new frame for 1.05 s")
    assert fault.value.kind == "no_frame"
    assert world.cameras["wrist"].read().t == pytest.approx(clock.now(), abs=1 / 15)


def test_camera_ok_fails_in_a_mission_once_the_camera_freezes(write):
    path = write(
        "m.yaml",
        """
        mission: frozen_camera
        world: {backend: sim, scene: iron_shelf, depth: none, resolution_scale: 0.25}
        executive: {rate_hz: 20, max_duration_s: 10}
        tree:
          sequence:
            name: main
            children:
              - wait: {duration: 0.5}
              - camera_ok: {name: streaming, camera: static, max_age_s: 0.5}
              - wait: {duration: 1.0}
              - camera_ok: {name: frozen, camera: static, max_age_s: 0.5}
        """,
    )
    freeze = "world.faults=[{kind: freeze, camera: static, at_s: 0.8}]"
    result, run = run_mission(path, overrides=[freeze], record=False)
    assert result.exit_code == 1
    assert "main/frozen: camera 'static': no new frame for" in result.message
    assert run.executive.stats["main/streaming"].successes == 1
    (event,) = run.runtime.events.of_kind("camera_fault")
    assert event["camera"] == "static" and event["node"] == "main/frozen"
    assert event["fault"] == "no_frame" and "no new frame" in event["why"]


def test_dropped_frames_are_not_fitted_twice_and_are_counted():
    fps = 15.0
    world = _world(
        depth="sensor",
        resolution_scale=0.25,
        faults=[{"kind": "drop", "camera": "static", "fraction": 0.5, "at_s": 0.3, "for_s": 1.0}],
    )
    svc, tracker, _ = _tracking(world, rate_hz=fps)  # a step every frame period
    _run(svc, world.clock, [k / fps for k in range(30)])
    dropped = [k for k in range(30) if not world.faults.delivered("static", k, fps)]
    assert 3 <= len(dropped) <= 12  # about half of the 15 frames in the window
    fitted = [round(f.t * fps) for f in tracker.fitted]
    assert fitted == [k for k in range(30) if k not in dropped]
    assert svc.skipped == {"not_new": len(dropped)}
    assert svc.camera_fault == ""  # a frame or two missing is no fault


def test_tracking_fits_no_black_or_saturated_frame_and_reports_the_fault():
    world = _world(
        depth="sensor",
        resolution_scale=0.25,
        faults=[
            {"kind": "black", "camera": "static", "at_s": 0.4, "for_s": 0.4},
            {"kind": "saturated", "camera": "static", "at_s": 1.0, "for_s": 0.2},
        ],
    )
    svc, tracker, reports = _tracking(world, rate_hz=5.0)
    _run(svc, world.clock, [0.0, 0.2, 0.4, 0.6])
    assert svc.camera_fault.startswith("camera 'static': black frame")
    _run(svc, world.clock, [0.8, 1.0, 1.2, 1.4])  # saturated at 1.0 s, then good again
    fitted = [round(f.t, 2) for f in tracker.fitted]
    assert fitted == [0.0, 0.2, 0.8, 1.2, 1.4]
    assert all(image_fault(f.left) is None for f in tracker.fitted)
    assert svc.skipped == {"black": 2, "saturated": 1}
    assert svc.camera_fault == ""  # cleared by the good frame at 1.2 s
    kinds = [kind for _, kind in reports]
    assert kinds == [None, None, "black", "black", None, "saturated", None, None]


def test_tracking_ok_and_camera_ok_fail_while_the_tracking_camera_is_blind(write):
    path = write(
        "m.yaml",
        """
        mission: blind_tracking
        world:
          backend: sim
          scene: iron_shelf
          depth: sensor
          resolution_scale: 0.5
          faults: [{kind: black, camera: static, at_s: 0.5, for_s: 0.5}]
        executive: {rate_hz: 20, max_duration_s: 10}
        tree:
          sequence:
            name: main
            children:
              - oracle_model: {}
              - track: {name: track, rate_hz: 5, objects: [clothes_iron], iterations: 2, width: 80}
              - wait: {duration: 0.75}
              - inverter: {child: {tracking_ok: {object: clothes_iron, allow_uncertain: true}}}
              - inverter: {child: {camera_ok: {camera: static}}}
              - wait: {duration: 0.6}
              - tracking_ok: {object: clothes_iron, allow_uncertain: true}
              - camera_ok: {camera: static}
        """,
    )
    result, run = run_mission(path, record=False)
    assert result.exit_code == 0, result.message
    history = run.runtime.services["tracking"].history
    assert history and not any(0.5 <= h.t < 1.0 for h in history)  # nothing fitted blind
    skipped = run.runtime.metrics["tracking"]["skipped_frames"]
    assert set(skipped) == {"black"} and skipped["black"] >= 2
    events = [e for e in run.runtime.events.events if e["event"].startswith("camera_")]
    assert [(e["event"], e["node"]) for e in events] == [
        ("camera_fault", "main/track"),
        ("camera_recovered", "main/track"),
    ]
    assert events[0]["fault"] == "black" and 0.5 <= events[0]["t"] < 1.0


def test_the_marker_watch_follows_a_fresh_pose_holds_a_stale_one_and_gives_up_when_lost():
    watch = MarkerWatch(max_age_s=0.5, lost_s=2.0, started_t=0.0)
    assert watch.update(0.1) == "wait"  # never seen: the first look is on its way
    watch.seen(0.1)
    assert watch.update(0.5) == "follow"
    assert watch.update(0.6) == "follow"  # 0.5 s old: still fresh
    assert [watch.update(t) for t in (0.7, 1.0, 1.3)] == ["hold"] * 3
    watch.seen(1.25)  # seen again within lost_s: carry on
    assert watch.update(1.4) == "follow"
    assert watch.holds == 1 and watch.held_s == pytest.approx(0.7)  # 0.7 -> 1.4 s
    assert watch.update(2.0) == "hold" and watch.holds == 2
    assert watch.update(3.25) == "hold"  # 2.0 s unseen: the limit itself still holds
    assert watch.update(3.3) == "lost"
    never = MarkerWatch(max_age_s=0.5, lost_s=2.0, started_t=1.0)
    assert never.update(2.9) == "wait" and never.update(3.1) == "lost"
    assert never.held_s == 0.0  # waiting for a first sighting is not holding


def test_a_marker_hidden_by_the_arm_or_tool_stays_fresh_only_within_its_bound():
    watch = MarkerWatch(max_age_s=0.5, lost_s=2.0, started_t=0.0, hidden_max_s=3.0)
    watch.hidden(0.1)  # never seen: a hidden look keeps nothing
    assert watch.update(0.2) == "wait" and watch.kept_t is None
    watch.seen(0.2)
    for t in np.arange(0.4, 3.3, 0.2):  # the tool over the marker: every look misses it
        watch.hidden(float(t))
        assert watch.update(float(t) + 0.05) == "follow"
    # past 0.2 + 3.0 s the hidden looks count no more: the pose ages from 3.2 s
    watch.hidden(4.0)
    assert watch.age(4.0) == pytest.approx(0.8) and watch.update(4.0) == "hold"
    assert watch.unseen_for(4.0) == pytest.approx(3.8)
    assert watch.update(5.25) == "lost"
    watch.seen(5.3)  # seen again: the stretch bridged by hidden looks is recorded
    assert watch.longest_hidden_s == pytest.approx(5.1) and watch.update(5.4) == "follow"
    unbounded = MarkerWatch(max_age_s=0.5, lost_s=2.0, started_t=0.0)
    unbounded.seen(0.0)
    unbounded.hidden(60.0)
    assert unbounded.update(60.1) == "follow"


def test_the_lost_marker_message_names_marker_camera_time_and_the_bounds_it_ran_into():
    from pogs_bt.behaviors.servo import Servo
    from pogs_bt.manipulation.marker_watch import lost_message

    params = Servo.Params(tool="drill", tip=[0, 0, 0.1], axis=[0, 0, 1], offset=[0, 0, 0.3])
    watch = MarkerWatch(max_age_s=0.5, lost_s=2.0, started_t=0.0)
    watch.seen(1.0)
    watch.hidden(1.5)  # hidden once, then missed unexplained: lost, bound unset
    message = lost_message(watch, params, 3.6)
    assert message == ("marker 7 not seen by the static camera for 2.6 s (marker_lost_s 2)"), (
        message
    )
    bounded = params.model_copy(update={"marker_hidden_max_s": 5.0})
    assert "marker_hidden_max_s 5" in lost_message(watch, bounded, 8.0, "black frame")
    assert lost_message(watch, bounded, 8.0, "black frame").endswith("; black frame")


SERVO_MISSION = """
mission: servo_marker_hidden
world: {backend: sim, scene: drill_servo, depth: none}
executive: {rate_hz: 20, max_duration_s: 20}
plugins: [support_hold]
tree:
  sequence:
    name: main
    children:
      - hold_for_test: {object: drill}
      - servo:
          name: servo
          tool: drill
          tip: [0.0, 0.0, 0.1]
          axis: [0.0, 0.0, 1.0]
          offset: [0.0, 0.0, 0.35]
          duration_s: 3.0
          tolerance: 0.05
          tolerance_deg: 10
"""


def _servo_run(write, hide: str) -> tuple:
    """The servo mission with the marker hidden from the static camera as ``hide`` says,
    and the arm's largest joint speed (rad/s) at each tick."""
    path = write("servo.yaml", SERVO_MISSION)
    speeds: list[tuple[float, float]] = []

    def arm_speed(executive, changes) -> None:
        robot = executive.runtime.world.robot
        speeds.append((executive.runtime.clock.now(), float(np.abs(robot.qd).max())))

    fault = f"world.faults=[{{kind: hide_marker, camera: static, {hide}}}]"
    result, run = run_mission(
        path,
        overrides=[fault],
        record=False,
        observers=[arm_speed],
        plugin_modules=["support_hold"],
    )
    return result, run.runtime.metrics["servo"][0], speeds


def test_the_servo_holds_still_on_a_stale_marker_and_resumes_when_it_is_seen_again(write):
    # hidden from 0.4 s to 1.6 s, while the arm is on its way to the goal
    result, summary, speeds = _servo_run(write, "at_s: 0.4, for_s: 1.2")
    assert result.exit_code == 0, result.message
    assert max(v for t, v in speeds if 0.2 < t < 0.4) > 0.3  # moving when the marker went
    # last seen in a frame from before 0.4 s: still from 0.9 + braking until seen again
    assert max(v for t, v in speeds if 1.2 < t < 1.6) < 1e-9
    assert max(v for t, v in speeds if 1.6 < t < 2.6) > 0.05  # on its way again
    assert summary["marker_holds"] == 1 and 0.6 < summary["marker_held_s"] < 1.2
    assert summary["final_inside"] and summary["ok"]


def test_the_servo_fails_naming_marker_and_camera_when_the_marker_stays_lost(write):
    result, summary, speeds = _servo_run(write, "at_s: 0.4")
    assert result.exit_code == 1
    assert "marker 7 not seen by the static camera for 2.0 s" in result.message
    assert summary["ok"] is False and "marker 7" in summary["why"]
    end = speeds[-1][0]
    assert 2.2 < end < 2.6 and math.isclose(speeds[-1][1], 0.0, abs_tol=1e-9)


def test_a_point_behind_a_shape_is_hidden_one_beside_or_in_front_is_not():
    from pogs_bt.perception.cameras import Intrinsics, look_at
    from pogs_bt.perception.occlusion import hidden_behind
    from pogs_bt.shapes import box

    intr = Intrinsics.from_fov(320, 240, 60.0)
    T_world_camera = look_at(np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 0.0]))
    blocker = box((0.1, 0.1, 0.02), (0.0, 0.0, 0.5))
    behind = np.array([[0.0, 0.0, 0.0]])
    beside = np.array([[0.3, 0.0, 0.0]])
    in_front = np.array([[0.0, 0.0, 0.8]])
    assert hidden_behind(behind, [blocker], T_world_camera, intr)
    assert not hidden_behind(beside, [blocker], T_world_camera, intr)
    assert not hidden_behind(in_front, [blocker], T_world_camera, intr)
    assert not hidden_behind(behind, [], T_world_camera, intr)
    # a held object's points count as one convex part
    points = np.random.default_rng(0).uniform(-0.05, 0.05, (50, 3)) + np.array([0.0, 0.0, 0.5])
    assert hidden_behind(behind, [(points, None)], T_world_camera, intr)


def test_a_camera_is_at_fault_while_any_consumer_says_so_and_recovers_once():
    from pogs_bt.perception.cameras import CameraFault
    from pogs_bt.perception.frame_checks import CameraHealth

    health = CameraHealth("static")
    black = CameraFault("static", "black frame", "black")
    assert health.report(1.0, black, "tracking") == "camera_fault"
    assert health.report(1.1, None, "camera_ok") is None  # another's good frame: still at fault
    assert health.kind == "black"
    assert health.report(1.2, None, "tracking") == "camera_recovered"
    stale = CameraFault("static", "0.8 s old", "stale")
    assert health.report(1.3, stale, "tracking") is None and health.kind == ""  # its own limit

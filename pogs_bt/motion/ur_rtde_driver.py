"""The real UR arm over ur-rtde: servoJ streaming of checked ruckig samples.

Safety habits:
* every sample sent with servoJ has passed the robot's
  :class:`~pogs_bt.motion.gate.SafetyGate`: a planned move is checked whole, as
  resampled for the controller, before its first sample; a servo sample each
  control cycle (a refused one stops the arm with the controller's own stop); a
  streamed stop is checked whole, else the controller's stop is used;
* the ur-rtde watchdog is enabled whenever we stream and kicked every control
  cycle, so a stalled process stops the arm instead of leaving it on its last
  command;
* servoJ (holds the last target) rather than speedJ (repeats the last speed);
* protective stop, emergency stop, robot and safety mode and program state are
  read before and during every motion; a fault, a refused command or a lost
  connection ends the motion with FAILURE and the arm stopped;
* a dropped connection is retried with back-off; a failed connect names the host
  and what to check.

``control_factory`` / ``receive_factory`` make the ur-rtde objects; tests inject
fakes with the same methods.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from pogs_bt.errors import DriverError
from pogs_bt.jobs import JobContext, JobFailed, ThreadJob
from pogs_bt.motion.kinematics import URKinematics
from pogs_bt.motion.robot import Robot, RobotState
from pogs_bt.motion.safety import SafetyViolation
from pogs_bt.motion.trajectory import JointTrajectory, MotionPlanner, OnlineServo

log = logging.getLogger("pogs_bt.motion.ur")

ROBOT_MODE_RUNNING = 7
SAFETY_MODE_NORMAL = 1
SAFETY_MODE_REDUCED = 2


def _default_control(host: str, frequency: float) -> Any:
    import rtde_control

    return rtde_control.RTDEControlInterface(host, frequency)


def _default_receive(host: str, frequency: float) -> Any:
    import rtde_receive

    return rtde_receive.RTDEReceiveInterface(host, frequency)


class _StreamJob(ThreadJob):
    compute = False  # real time, not compute: never holds a simulated clock


class URRobot(Robot):
    """A UR5/UR5e/UR10e driven through ur-rtde."""

    def __init__(
        self,
        host: str,
        kin: URKinematics,
        planner: MotionPlanner,
        frequency_hz: float | None = None,
        watchdog_hz: float = 10.0,
        lookahead_s: float = 0.1,
        gain: float = 300.0,
        control_factory: Callable[[str, float], Any] = _default_control,
        receive_factory: Callable[[str, float], Any] = _default_receive,
        connect_attempts: int = 3,
        backoff_s: float = 0.5,
    ) -> None:
        self.host = host
        self.kin = kin
        self.planner = planner
        self.gate = planner.gate
        self.frequency = frequency_hz or kin.model.controller_hz
        self.dt = 1.0 / self.frequency
        self.watchdog_hz = watchdog_hz
        self.lookahead_s, self.gain = lookahead_s, gain
        self._control_factory, self._receive_factory = control_factory, receive_factory
        self.connect_attempts, self.backoff_s = connect_attempts, backoff_s
        self._lock = threading.RLock()
        self._streaming: _StreamJob | None = None
        self._servo_thread: threading.Thread | None = None
        self._servo_goal: np.ndarray | None = None
        self._servo_session = threading.Event()  # set: the current servo session must stop
        self.takeover_timeout_s = 3.0  # how long a new command waits for the last one's stop
        self.rtde_c = self._connect(self._control_factory, "control")
        self.rtde_r = self._connect(self._receive_factory, "receive")

    # --- connection -----------------------------------------------------------------------
    def _connect(self, factory: Callable[[str, float], Any], what: str) -> Any:
        last: Exception | None = None
        for attempt in range(self.connect_attempts):
            try:
                return factory(self.host, self.frequency)
            except Exception as exc:  # ur-rtde raises RuntimeError on connection failures
                last = exc
                time.sleep(self.backoff_s * (2**attempt))
        raise DriverError(
            f"UR robot at {self.host}: cannot open the RTDE {what} interface after "
            f"{self.connect_attempts} attempts ({last}). Check: the arm is powered and booted, "
            f"'ping {self.host}' answers, the pendant is in Remote Control mode, no other program "
            "holds the RTDE connection, and any protective stop is cleared."
        )

    def ensure_connected(self) -> None:
        """Reconnect with exponential back-off if either interface dropped."""
        for iface, what in ((self.rtde_c, "control"), (self.rtde_r, "receive")):
            if iface.isConnected():
                continue
            for attempt in range(self.connect_attempts):
                log.warning(
                    "UR %s: RTDE %s disconnected, reconnecting (%d)", self.host, what, attempt + 1
                )
                try:
                    if iface.reconnect():
                        break
                except Exception as exc:
                    log.debug("reconnect failed: %s", exc)
                time.sleep(self.backoff_s * (2**attempt))
            else:
                raise DriverError(
                    f"UR robot at {self.host}: RTDE {what} connection lost and not restored after "
                    f"{self.connect_attempts} attempts; check the cable and the controller"
                )

    # --- state ------------------------------------------------------------------------------
    def state(self) -> RobotState:
        q = np.asarray(self.rtde_r.getActualQ(), float)
        qd = np.asarray(self.rtde_r.getActualQd(), float)
        moving = bool(np.any(np.abs(qd) > 1e-3))
        return RobotState(float(self.rtde_r.getTimestamp()), q, qd, self.kin.fk(q), moving)

    def faults(self) -> list[str]:
        found = []
        if not self.rtde_c.isConnected() or not self.rtde_r.isConnected():
            found.append(f"UR {self.host}: RTDE disconnected")
            return found
        if self.rtde_r.isEmergencyStopped():
            found.append(f"UR {self.host}: emergency stop pressed")
        if self.rtde_r.isProtectiveStopped():
            found.append(f"UR {self.host}: protective stop (clear it on the pendant)")
        mode = self.rtde_r.getRobotMode()
        if mode != ROBOT_MODE_RUNNING:
            found.append(f"UR {self.host}: robot mode {mode}, not running (7)")
        safety = self.rtde_r.getSafetyMode()
        if safety not in (SAFETY_MODE_NORMAL, SAFETY_MODE_REDUCED):
            found.append(f"UR {self.host}: safety mode {safety}")
        if not self.rtde_c.isProgramRunning():
            found.append(f"UR {self.host}: the RTDE control script is not running")
        return found

    # --- motion -----------------------------------------------------------------------------
    def tcp_force(self) -> float:
        """Magnitude of the force at the TCP (N), as the controller estimates it."""
        return float(np.linalg.norm(np.asarray(self.rtde_r.getActualTCPForce(), float)[:3]))

    def _stream(
        self,
        ctx: JobContext | None,
        samples: JointTrajectory,
        name: str,
        stop_at_force: float | None = None,
    ) -> dict[str, Any]:
        try:
            return self._stream_checked(ctx, samples, name, stop_at_force)
        except JobFailed:
            self._try_safe_stop()  # a fault, or a sample the controller did not take
            raise
        except Exception as exc:  # ur-rtde raises RuntimeError when the link drops
            self._try_safe_stop()
            raise JobFailed(
                f"{name}: UR {self.host}: {type(exc).__name__}: {exc}; the motion was "
                "abandoned (the controller's watchdog stops the arm). Check the network "
                "cable and the pendant."
            ) from None

    def _send(self, q: np.ndarray, what: str) -> None:
        ok = self.rtde_c.servoJ(list(map(float, q)), 0.0, 0.0, self.dt, self.lookahead_s, self.gain)
        if ok is False:  # ur-rtde answers False when the controller did not take it
            raise JobFailed(f"{what}: UR {self.host} refused servoJ; {self._fault_text()}")
        self.rtde_c.kickWatchdog()

    def _fault_text(self) -> str:
        try:
            faults = self.faults()
        except Exception as exc:
            return f"its state cannot be read ({exc})"
        return "; ".join(faults) if faults else "no fault reported"

    def _stream_checked(
        self,
        ctx: JobContext | None,
        samples: JointTrajectory,
        name: str,
        stop_at_force: float | None,
    ) -> dict[str, Any]:
        c = self.rtde_c
        c.setWatchdog(self.watchdog_hz)
        if stop_at_force is not None:
            c.zeroFtSensor()  # the held object's weight is not a contact
        n = len(samples.t)
        for i, q in enumerate(samples.q):
            last = max(i - 1, 0)  # the last sample sent: a stop starts from it
            if ctx is not None and ctx.cancelled:
                self._decelerate_and_stop(samples.q[last], samples.qd[last], samples.qdd[last])
                return {"contact": False}
            if stop_at_force is not None and self.tcp_force() > stop_at_force:
                q_contact = np.asarray(self.rtde_r.getActualQ(), float)
                self._decelerate_and_stop(samples.q[last], samples.qd[last], samples.qdd[last])
                return {"contact": True, "q_contact": q_contact}
            t_start = c.initPeriod()
            self._send(q, name)
            if i % 10 == 0 or i == n - 1:
                faults = self.faults()
                if faults:
                    raise JobFailed(f"{name}: " + "; ".join(faults))
                if ctx is not None:
                    ctx.report((i + 1) / n, f"{name} {i + 1}/{n}")
            c.waitPeriod(t_start)
        c.servoStop()
        return {"contact": False}

    def _decelerate_and_stop(self, q: np.ndarray, qd: np.ndarray, qdd: np.ndarray) -> None:
        """Stream a within-limits deceleration from the last state commanded (q, qd, qdd),
        then end servo mode; where the gate refuses that stop (or it cannot be planned),
        the controller's own stop instead."""
        try:
            stop = JointTrajectory.from_ruckig(self.gate.stop_trajectory(q, qd, qdd), self.dt)
            self.gate.check_trajectory(stop)
            c = self.rtde_c
            for q_stop in stop.q[1:]:  # the first is the sample already sent
                t_start = c.initPeriod()
                self._send(q_stop, "stop")
                c.waitPeriod(t_start)
            c.servoStop()
        except Exception as exc:
            log.error("UR %s: streamed stop not used (%s); using stopJ", self.host, exc)
            self._try_safe_stop()

    def _safe_stop(self) -> None:
        """The controller's own stop, at the deceleration the gate's braking distance
        assumes (a gentler one would carry the arm further than was checked)."""
        a = self.gate.stop_deceleration
        try:
            self.rtde_c.servoStop(a)
        finally:
            self.rtde_c.stopJ(a)

    def _try_safe_stop(self) -> None:
        """The controller's stop, where the controller can still be told anything."""
        try:
            self._safe_stop()
        except Exception as exc:
            log.error("UR %s: stop command failed (%s)", self.host, exc)

    def execute(
        self, traj: JointTrajectory, name: str = "move", stop_at_force: float | None = None
    ) -> _StreamJob:
        into_contact = stop_at_force is not None  # a guarded move may be planned into contact
        self.gate.check_trajectory(traj, into_contact)
        self.ensure_connected()
        faults = self.faults()
        if faults:
            raise JobFailed(f"{name}: " + "; ".join(faults))
        with self._lock:
            self._take_over(name)
            q_now = np.asarray(self.rtde_r.getActualQ(), float)
            resampled = self._resample(traj)
            # checked as it will be sent, from where the arm is
            self.gate.check_start(q_now, resampled.q[0], self.dt)
            self.gate.check_trajectory(resampled, into_contact)
            self.servo_error = None
            job = _StreamJob(name, lambda ctx: self._stream(ctx, resampled, name, stop_at_force))
            self._streaming = job
        return job

    def _take_over(self, what: str) -> None:
        """Make this command the only one driving the arm: end a servo session, wait for
        a cancelled move to finish its stop; refuse while either goes on (two threads
        streaming servoJ in turn would send steps nothing checked). Under ``_lock``."""
        self.end_servo()
        if self._servo_thread is not None and self._servo_thread.is_alive():
            raise JobFailed(f"{what}: UR {self.host}: the servo session has not stopped")
        job = self._streaming
        if job is not None and not job.state.done:
            job.cancel()
            if not job.join(self.takeover_timeout_s):
                raise JobFailed(f"{what}: UR {self.host}: the previous motion has not stopped")

    def _resample(self, traj: JointTrajectory) -> JointTrajectory:
        """The trajectory at the controller's period, linear between its samples."""
        n = max(2, int(np.ceil(traj.duration / self.dt)) + 1)
        times = np.linspace(0.0, traj.duration, n)
        src = np.clip(traj.t, 0.0, traj.duration)
        q, qd, qdd = (
            np.stack([np.interp(times, src, arr[:, j]) for j in range(6)], axis=1)
            for arr in (traj.q, traj.qd, traj.qdd)
        )
        qd[-1] = qdd[-1] = 0.0
        return JointTrajectory(times, q, qd, qdd, traj.kind)

    def stop(self) -> None:
        self.end_servo()
        with self._lock:
            job = self._streaming
        if job is not None and not job.state.done:
            job.cancel()
            job.join(self.takeover_timeout_s)
        else:
            self._safe_stop()

    def servo(self, q_target: np.ndarray) -> None:
        target = self._servo_target(q_target)
        with self._lock:
            self._servo_goal = target
            thread = self._servo_thread
            if thread is not None and thread.is_alive():
                if not self._servo_session.is_set():
                    return  # the session goes on with the new target
                raise DriverError(f"UR {self.host}: the last servo session has not stopped")
            if self.servo_error is not None:  # it ended on its own after the check above
                error, self.servo_error = self.servo_error, None
                raise error
            job = self._streaming
            if job is not None and not job.state.done:
                job.cancel()  # a move in progress stops first
                if not job.join(self.takeover_timeout_s):
                    raise DriverError(f"UR {self.host}: the previous motion has not stopped")
            self._servo_session = threading.Event()
            self._servo_thread = threading.Thread(
                target=self._servo_loop, args=(self._servo_session,), daemon=True, name="ur-servo"
            )
            self._servo_thread.start()

    def _servo_loop(self, stop: threading.Event) -> None:
        """Follow the servo target at the controller's rate until ``stop`` is set (this
        session's own), each sample passed by the gate; a refused sample, a fault or a
        lost link stops the arm and ends the session with ``servo_error`` set."""
        c = self.rtde_c
        try:
            c.setWatchdog(self.watchdog_hz)
            q_sent = np.asarray(self.rtde_r.getActualQ(), float)
            otg = OnlineServo(self.planner, q_sent, dt=self.dt)
            otg.reset(q_sent, np.asarray(self.rtde_r.getActualQd(), float))
            cycle = 0
            while not stop.is_set():
                t_start = c.initPeriod()
                q, qd, qdd = otg.step(self._servo_goal)
                self.gate.check_servo_step(q_sent, q, qd, qdd, self.dt, cycle * self.dt)
                self._send(q, "servo")
                q_sent = q
                cycle += 1
                if (
                    self.rtde_r.isProtectiveStopped()
                    or self.rtde_r.isEmergencyStopped()
                    or (cycle % 10 == 0 and self.faults())
                ):
                    self._try_safe_stop()
                    self.servo_error = DriverError(f"servo stopped: {self._fault_text()}")
                    return
                c.waitPeriod(t_start)
        except SafetyViolation as exc:
            self._try_safe_stop()
            self.servo_error = exc
            return
        except JobFailed as exc:
            self._try_safe_stop()
            self.servo_error = DriverError(str(exc))
            return
        except Exception as exc:  # the link dropped, the controller refused, ruckig failed
            self._try_safe_stop()
            self.servo_error = DriverError(
                f"servo stopped: UR {self.host}: {type(exc).__name__}: {exc}"
            )
            return
        self._decelerate_and_stop(*otg.state)

    def end_servo(self) -> None:
        """Stop the servo session and wait for its stop; a session whose thread does not
        end in time is told to stop the arm, and kept (no new one starts meanwhile)."""
        thread = self._servo_thread
        if thread is None:
            return
        self._servo_session.set()
        thread.join(self.takeover_timeout_s)
        if thread.is_alive():
            log.error("UR %s: the servo thread did not end; stopping the arm", self.host)
            self._try_safe_stop()
            return
        self._servo_thread = None

    def close(self) -> None:
        self.stop()
        for iface in (self.rtde_c, self.rtde_r):
            disconnect = getattr(iface, "disconnect", None)
            if callable(disconnect):
                disconnect()

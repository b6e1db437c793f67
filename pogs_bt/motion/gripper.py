"""Parallel grippers: the interface, the simulated one, and a Robotiq 2F over the URCap socket.

The Robotiq URCap listens on TCP port 63352 and speaks one ASCII command per line:
``SET VAR VALUE`` (answered ``ack``) and ``GET VAR`` (answered ``VAR VALUE``), with
ACT (activate), GTO (go to), POS (0 open .. 255 closed), SPE (speed), FOR (force),
OBJ (0 moving, 1 contact opening, 2 contact closing, 3 at target) and STA (3 active).
"""

from __future__ import annotations

import socket
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable

from pogs_bt.clock import SimClock
from pogs_bt.errors import DriverError
from pogs_bt.jobs import Job, JobContext, JobFailed, SteppedJob, ThreadJob


class Gripper(ABC):
    """Open, close, width, and whether fingers stopped on an object."""

    stroke: float

    @abstractmethod
    def open(self, speed: float | None = None, force: float | None = None) -> Job: ...

    @abstractmethod
    def close(self, speed: float | None = None, force: float | None = None) -> Job: ...

    @abstractmethod
    def width(self) -> float:
        """Current opening between the fingers, m."""

    @abstractmethod
    def object_detected(self) -> bool:
        """True when the last close stopped on something before closing fully."""


class _GripperMotion(SteppedJob):
    def __init__(self, gripper: SimGripper, target: float, name: str) -> None:
        super().__init__(name)
        self.gripper, self.target = gripper, target

    def start(self) -> None:
        super().start()
        self.gripper._target = self.target

    def step(self, now: float) -> bool:
        return self.gripper._settled

    def cancel(self) -> None:
        self.gripper._target = self.gripper._width
        super().cancel()


class SimGripper(Gripper):
    """Fingers move at ``speed`` on the sim clock; closing stops where they meet an object.

    ``contact_width`` is supplied by the simulated world: called with nothing, it
    returns the opening at which the fingers would touch an object now (None when
    nothing lies between them). It is asked once per close, when the fingers start
    moving: the answer cannot change while they close (nothing else moves then), and
    asking on every clock sub-step would cast the contact rays hundreds of times.
    """

    def __init__(self, clock: SimClock, stroke: float = 0.085, speed: float = 0.1) -> None:
        self.stroke = stroke
        self.speed = speed
        self._width = stroke
        self._target = stroke
        self._holding = False
        self._settled = True
        self._contact: tuple[float | None] | None = None  # this close's answer, once asked
        self.contact_width: Callable[[], float | None] = lambda: None
        self.on_close: Callable[[float], None] = lambda width: None
        self.on_open: Callable[[], None] = lambda: None
        clock.add_stepper(self._step)

    def open(self, speed: float | None = None, force: float | None = None) -> Job:
        self.speed = speed or self.speed
        self._holding = False
        self._settled = False
        self.on_open()
        return _GripperMotion(self, self.stroke, "open gripper")

    def close(self, speed: float | None = None, force: float | None = None) -> Job:
        self.speed = speed or self.speed
        self._settled = False
        self._contact = None
        return _GripperMotion(self, 0.0, "close gripper")

    def width(self) -> float:
        return self._width

    def object_detected(self) -> bool:
        return self._holding

    def _step(self, t0: float, t1: float) -> None:
        if self._settled:
            return
        step = self.speed * (t1 - t0)
        if self._target < self._width:
            if self._contact is None:
                self._contact = (self.contact_width(),)
            stop_at = self._contact[0]
            floor = max(self._target, stop_at if stop_at is not None else -1.0)
            self._width = max(floor, self._width - step)
            if self._width <= floor + 1e-12:
                self._width = floor
                self._settled = True
                self._holding = stop_at is not None and floor > self._target + 1e-4
                if self._holding:
                    self.on_close(self._width)
        else:
            self._width = min(self._target, self._width + step)
            self._settled = self._width >= self._target - 1e-12


class _IoJob(ThreadJob):
    """Talks to a device on a thread; not compute, so simulated time does not wait for it."""

    compute = False


class RobotiqGripper(Gripper):
    """Robotiq 2F-85/2F-140 through the URCap socket (port 63352)."""

    def __init__(
        self,
        host: str,
        port: int = 63352,
        stroke: float = 0.085,
        timeout_s: float = 2.0,
        speed: float = 0.1,
        force: float = 0.5,
        closed_pos: int = 255,
    ) -> None:
        self.host, self.port, self.stroke, self.timeout_s = host, port, stroke, timeout_s
        self.default_speed, self.default_force = speed, force
        self.closed_pos = closed_pos
        self._sock: socket.socket | None = None
        self._lock = threading.Lock()

    # --- protocol ---------------------------------------------------------------------
    def connect(self) -> None:
        try:
            self._sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
        except OSError as exc:
            raise DriverError(
                f"Robotiq gripper at {self.host}:{self.port}: cannot connect ({exc}). Check the "
                "Robotiq URCap is installed and the gripper is powered and connected to the arm."
            ) from None

    def close_connection(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def _command(self, line: str) -> str:
        with self._lock:
            for attempt in (1, 2):
                if self._sock is None:
                    self.connect()
                assert self._sock is not None
                try:
                    self._sock.sendall((line + "\n").encode("ascii"))
                    reply = self._read_line()
                    return reply
                except (OSError, ConnectionError) as exc:
                    self.close_connection()
                    if attempt == 2:
                        raise DriverError(
                            f"Robotiq gripper at {self.host}:{self.port}: '{line}' failed "
                            f"({type(exc).__name__}: {exc}); the connection was dropped twice"
                        ) from None
        raise AssertionError("unreachable")

    def _read_line(self) -> str:
        assert self._sock is not None
        data = b""
        while not data.endswith(b"\n"):
            chunk = self._sock.recv(64)
            if not chunk:
                raise ConnectionError("connection closed by the gripper")
            data += chunk
        return data.decode("ascii").strip()

    def set(self, var: str, value: int) -> None:
        reply = self._command(f"SET {var} {int(value)}")
        if reply != "ack":
            raise DriverError(f"Robotiq gripper: SET {var} {value} answered {reply!r}, not 'ack'")

    def get(self, var: str) -> int:
        reply = self._command(f"GET {var}")
        name, _, value = reply.partition(" ")
        if name != var or not value.strip().lstrip("-").isdigit():
            raise DriverError(f"Robotiq gripper: GET {var} answered {reply!r}")
        return int(value)

    def activate(self, timeout_s: float = 5.0) -> None:
        if self.get("STA") == 3:
            return
        self.set("ACT", 1)
        deadline = time.monotonic() + timeout_s
        while self.get("STA") != 3:
            if time.monotonic() > deadline:
                raise DriverError("Robotiq gripper did not finish activating (STA never reached 3)")
            time.sleep(0.05)

    # --- Gripper ----------------------------------------------------------------------
    def _pos_for_width(self, width: float) -> int:
        frac = 1.0 - max(0.0, min(1.0, width / self.stroke))
        return round(frac * self.closed_pos)

    def width(self) -> float:
        return self.stroke * (1.0 - self.get("POS") / self.closed_pos)

    def object_detected(self) -> bool:
        return self.get("OBJ") == 2

    def _move(self, pos: int, speed: float | None, force: float | None, name: str) -> Job:
        spe = round(255 * min(1.0, (speed or self.default_speed) / 0.15))
        fo = round(255 * (self.default_force if force is None else force))

        def run(ctx: JobContext) -> int:
            self.set("SPE", spe)
            self.set("FOR", fo)
            self.set("POS", pos)
            self.set("GTO", 1)
            deadline = time.monotonic() + 5.0
            while True:
                ctx.check_cancelled()
                obj = self.get("OBJ")
                if obj in (1, 2, 3):
                    ctx.report(1.0, {1: "stopped on contact", 2: "holding", 3: "at target"}[obj])
                    return obj
                if time.monotonic() > deadline:
                    raise JobFailed(f"{name}: gripper still moving after 5 s")
                time.sleep(0.02)

        return _IoJob(name, run)

    def open(self, speed: float | None = None, force: float | None = None) -> Job:
        return self._move(0, speed, force, "open gripper")

    def close(self, speed: float | None = None, force: float | None = None) -> Job:
        return self._move(self.closed_pos, speed, force, "close gripper")

"""Parallel grippers: the interface, the simulated one, and a Robotiq 2F over the URCap socket.

The Robotiq URCap listens on TCP port 63352 and speaks one ASCII command per line:
``SET VAR VALUE`` (answered ``ack``) and ``GET VAR`` (answered ``VAR VALUE``), with
ACT (activate), GTO (go to; 0 stops the fingers), POS (0 open .. 255 closed; read, the
fingers' actual position), PRE (echo of the requested position), SPE (speed), FOR (force),
OBJ (0 moving, 1 contact opening, 2 contact closing, 3 at target), STA (3 active) and FLT.
"""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Callable
from typing import TypeVar

from pogs_bt.clock import SimClock
from pogs_bt.errors import DriverError
from pogs_bt.jobs import Job, JobCancelled, JobContext, JobFailed, SteppedJob, ThreadJob

_T = TypeVar("_T")

# Full opening between the fingers (m) of each Robotiq two-finger model.
ROBOTIQ_STROKES: dict[str, float] = {"2f85": 0.085, "2f140": 0.140}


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

    def __init__(
        self, clock: SimClock, stroke: float = ROBOTIQ_STROKES["2f85"], speed: float = 0.1
    ) -> None:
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


_MAX_REPLY_BYTES = 64  # URCap replies are a few bytes ("ack", "POS 255"); more is not the URCap
_REGISTER_MAX = 255  # every URCap register is one byte
_MOVED_COUNTS = 2  # a change of at most this many position counts is no movement
_POLL_S = 0.02  # pause between status polls of a move or an activation

_WRONG_PEER = "Check that {dev} is the Robotiq URCap's socket (port 63352), not another service"


class _BadReply(Exception):
    """A reply that cannot be the answer to the command sent; ``check`` says what to check."""

    def __init__(self, what: str, check: str) -> None:
        super().__init__(what)
        self.what, self.check = what, check


class _Dropped(Exception):
    """The URCap closed or reset the connection before a whole reply arrived."""


class _TimedOut(Exception):
    """The command's deadline passed before a whole reply arrived; ``received``: its start."""

    def __init__(self, received: bytes) -> None:
        super().__init__(received)
        self.received = received


class GripperJobFailed(DriverError, JobFailed):
    """A gripper job's failure: a DriverError (device, command, what to check) that ends the
    job FAILED with its message, a failed action for the tree rather than a crash."""


class RobotiqGripper(Gripper):
    """Robotiq 2F-85/2F-140 through the URCap socket (port 63352).

    Every failure is a :class:`DriverError` naming the device, the command and what to
    check. ``timeout_s`` bounds each command's whole exchange (connect, send, reply), and
    ``motion_timeout_s`` how long a move may wait for the fingers to stop, both in seconds.
    ``closed_pos`` is the position register's value with the fingers fully closed.
    """

    def __init__(
        self,
        host: str,
        port: int = 63352,
        stroke: float = ROBOTIQ_STROKES["2f85"],
        timeout_s: float = 2.0,
        speed: float = 0.1,
        force: float = 0.5,
        closed_pos: int = 255,
        motion_timeout_s: float = 5.0,
    ) -> None:
        self.host, self.port, self.stroke, self.timeout_s = host, port, stroke, timeout_s
        self.default_speed, self.default_force = speed, force
        self.closed_pos = closed_pos
        self.motion_timeout_s = motion_timeout_s
        self._sock: socket.socket | None = None
        self._lock = threading.Lock()

    @property
    def device(self) -> str:
        """How messages name this gripper: ``Robotiq gripper at HOST:PORT``."""
        return f"Robotiq gripper at {self.host}:{self.port}"

    # --- protocol ---------------------------------------------------------------------
    def connect(self) -> None:
        """Open the connection now (commands otherwise open it when they need it)."""
        with self._lock:
            self._open(time.monotonic() + self.timeout_s)

    def _open(self, deadline: float, line: str = "") -> socket.socket:
        self.close_connection()
        try:
            sock = socket.create_connection((self.host, self.port), timeout=_remaining(deadline))
        except OSError as exc:
            command = f" to send '{line}'" if line else ""
            raise DriverError(
                f"{self.device}: cannot connect{command} ({exc}). Check the Robotiq URCap is "
                "installed and the gripper is powered and connected to the arm."
            ) from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock
        return sock

    def close_connection(self) -> None:
        """Close the socket; the next command opens a new connection."""
        sock, self._sock = self._sock, None
        if sock is not None:
            with contextlib.suppress(OSError):
                sock.close()

    def _fail(self, line: str, what: str, check: str) -> DriverError:
        return DriverError(f"{self.device}: '{line}' failed: {what}. {check}.")

    def _command(self, line: str, parse: Callable[[str], _T]) -> _T:
        """Send one command line and return ``parse`` of its reply, all within ``timeout_s``."""
        if not (line.isascii() and line.isprintable()):
            raise DriverError(f"{self.device}: {line!r} not sent: not a line of printable ASCII")
        if not self._lock.acquire(timeout=2 * self.timeout_s):
            raise self._fail(
                line,
                f"another command held the connection for over {2 * self.timeout_s:g} s",
                "Check the gripper answers (a slow URCap: raise timeout_s)",
            )
        try:
            deadline = time.monotonic() + self.timeout_s
            for attempt in (1, 2):
                sock = self._sock or self._open(deadline, line)
                try:
                    return parse(self._exchange(sock, line, deadline))
                except _Dropped as exc:
                    # the URCap closes idle connections when it restarts: one more try on a
                    # new connection, within the same deadline
                    self.close_connection()
                    if attempt == 2 or time.monotonic() >= deadline:
                        raise self._fail(
                            line,
                            f"{exc} (on a new connection too)" if attempt == 2 else str(exc),
                            "Check the gripper is powered and its cable connected, and the "
                            "robot's log for the URCap restarting",
                        ) from None
                except (_TimedOut, _BadReply) as exc:
                    # Drop the connection: a reply still on its way (a late one, the rest of
                    # a garbled one) would otherwise be read as the answer to the next command,
                    # and every answer after it would be one command behind. A new connection
                    # carries only replies to commands sent on it.
                    self.close_connection()
                    if isinstance(exc, _BadReply):
                        raise self._fail(line, exc.what, exc.check) from None
                    got = f" (received {exc.received!r})" if exc.received else ""
                    raise self._fail(
                        line,
                        f"no complete reply within {self.timeout_s:g} s{got}",
                        "Check the gripper is powered and the Robotiq URCap is running on "
                        "the robot (a slow URCap: raise timeout_s)",
                    ) from None
            raise AssertionError("unreachable: the second attempt returns or raises")
        finally:
            self._lock.release()

    def _exchange(self, sock: socket.socket, line: str, deadline: float) -> str:
        """Send ``line`` and read one reply line; _TimedOut, _Dropped or _BadReply."""
        buf = b""
        try:
            sock.settimeout(_remaining(deadline))
            sock.sendall((line + "\n").encode("ascii"))
            while b"\n" not in buf:
                if len(buf) >= _MAX_REPLY_BYTES:
                    raise _BadReply(
                        f"the reply passed {_MAX_REPLY_BYTES} bytes with no end of line "
                        f"({buf[:24]!r}...)",
                        _WRONG_PEER.format(dev=f"{self.host}:{self.port}"),
                    )
                sock.settimeout(_remaining(deadline))
                chunk = sock.recv(_MAX_REPLY_BYTES + 1 - len(buf))
                if not chunk:
                    raise _Dropped(
                        f"the gripper closed the connection mid-reply (after {buf!r})"
                        if buf
                        else "the gripper closed the connection without replying"
                    )
                buf += chunk
        except TimeoutError:
            raise _TimedOut(buf) from None
        except OSError as exc:  # reset, broken pipe: the peer went away
            raise _Dropped(f"the connection broke ({type(exc).__name__}: {exc})") from None
        raw, _, rest = buf.partition(b"\n")
        if rest:
            raise _BadReply(
                f"answered with more than one line ({buf!r})",
                _WRONG_PEER.format(dev=f"{self.host}:{self.port}"),
            )
        try:
            reply = raw.decode("ascii").strip()
        except UnicodeDecodeError:
            reply = ""
        if not reply.isprintable() or not reply:
            raise _BadReply(
                f"answered {raw!r}, not a line of printable ASCII",
                _WRONG_PEER.format(dev=f"{self.host}:{self.port}"),
            )
        return reply

    def set(self, var: str, value: int) -> None:
        """``SET VAR VALUE``; DriverError unless the URCap answers ``ack``."""

        def acked(reply: str) -> None:
            if reply != "ack":
                raise _BadReply(
                    f"answered {reply!r}, not 'ack'",
                    "Check the gripper is activated (STA 3) and reports no fault (GET FLT); "
                    "a reply to another command means replies were out of step (the "
                    "connection is reopened for the next command)",
                )

        self._command(f"SET {var} {int(value)}", acked)

    def get(self, var: str) -> int:
        """``GET VAR``: the register's value, 0..255; DriverError for any other answer."""

        def value_of(reply: str) -> int:
            name, _, value = reply.partition(" ")
            if name != var and (name == "ack" or (name.isalpha() and name.isupper())):
                raise _BadReply(
                    f"answered {reply!r}, the reply to another command",
                    "Replies were out of step (a late reply to an earlier command); the "
                    "connection is reopened for the next command. If it recurs, check the "
                    "URCap is not overloaded and raise timeout_s",
                )
            if name != var or not value.isdigit() or int(value) > _REGISTER_MAX:
                raise _BadReply(
                    f"answered {reply!r}, not '{var} <0..{_REGISTER_MAX}>'",
                    _WRONG_PEER.format(dev=f"{self.host}:{self.port}"),
                )
            return int(value)

        return self._command(f"GET {var}", value_of)

    def activate(self, timeout_s: float = 5.0) -> None:
        """Activate the gripper (it moves through its stroke) and wait, at most ``timeout_s``
        seconds, until it reports itself active (STA 3)."""
        if self.get("STA") == 3:
            return
        self.set("ACT", 1)
        deadline = time.monotonic() + timeout_s
        while (sta := self.get("STA")) != 3:
            left = deadline - time.monotonic()
            if left <= 0:
                raise DriverError(
                    f"{self.device}: did not finish activating within {timeout_s:g} s (STA "
                    f"{sta}; 3 is active). Check the gripper reports no fault (GET FLT) and "
                    "nothing blocks its fingers: activating moves them through the full stroke."
                )
            time.sleep(min(_POLL_S, left))

    # --- Gripper ----------------------------------------------------------------------
    def _pos_for_width(self, width: float) -> int:
        frac = 1.0 - max(0.0, min(1.0, width / self.stroke))
        return round(frac * self.closed_pos)

    def _width_at(self, pos: int) -> float:
        return self.stroke * (1.0 - max(0.0, min(1.0, pos / self.closed_pos)))

    def width(self) -> float:
        """Current opening between the fingers, m, from the position register (0..stroke)."""
        return self._width_at(self.get("POS"))

    def object_detected(self) -> bool:
        """True when the fingers stopped on contact while closing (OBJ 2) short of fully
        closed: at the fully closed position nothing is between them, whatever OBJ says."""
        return self.get("OBJ") == 2 and self.get("POS") < self.closed_pos

    def _stop_fingers(self) -> str:
        """Send ``SET GTO 0`` (the fingers stop where they are); '' or why it failed."""
        try:
            self.set("GTO", 0)
        except DriverError as exc:
            return str(exc)
        return ""

    def _move(self, pos: int, speed: float | None, force: float | None, name: str) -> Job:
        spe = round(255 * max(0.0, min(1.0, (speed or self.default_speed) / 0.15)))
        fo = round(255 * max(0.0, min(1.0, self.default_force if force is None else force)))
        closing = pos > 0

        def run(ctx: JobContext) -> int:
            try:
                return self._run_move(ctx, pos, spe, fo, name, closing)
            except JobCancelled:
                problem = self._stop_fingers()
                if problem:
                    raise GripperJobFailed(
                        f"{name}: cancelled, but the fingers could not be stopped: {problem}"
                    ) from None
                raise
            except GripperJobFailed:
                raise
            except DriverError as exc:
                raise GripperJobFailed(f"{name}: {exc}") from None

        return _IoJob(name, run)

    def _run_move(
        self, ctx: JobContext, pos: int, spe: int, fo: int, name: str, closing: bool
    ) -> int:
        """Command a move to ``pos`` and wait until the fingers stop; returns the final OBJ.

        A close that reaches its target with nothing between the fingers succeeds with a
        message saying so (the caller's check of :meth:`object_detected` decides); a move
        reported done while the fingers never left a position far from the target fails.
        """
        start = self.get("POS")
        for var, value in (("SPE", spe), ("FOR", fo), ("POS", pos), ("GTO", 1)):
            ctx.check_cancelled()
            self.set(var, value)
        deadline = time.monotonic() + self.motion_timeout_s
        taken = False
        while True:
            ctx.check_cancelled()
            # Until the gripper takes the new request (PRE, the echo of the requested
            # position, shows it) its status still describes the previous move: an OBJ 3
            # from an earlier open would read as this close having reached its target.
            pre = pos if taken else self.get("PRE")
            taken = pre == pos
            obj = self.get("OBJ") if taken else 0
            if obj != 0:
                break
            if time.monotonic() >= deadline:
                problem = self._stop_fingers()
                state = "still moving (OBJ 0)" if taken else f"not taken (PRE {pre}, not {pos})"
                stopped = (
                    f"and could not be stopped: {problem}"
                    if problem
                    else "so they were stopped (SET GTO 0)"
                )
                raise GripperJobFailed(
                    f"{name}: {self.device}: after {self.motion_timeout_s:g} s the move "
                    f"was {state}, {stopped}. Check nothing blocks the fingers and the gripper "
                    "reports no fault (GET FLT); a slow full stroke needs a longer "
                    "motion_timeout_s."
                )
            time.sleep(_POLL_S)
        final = self.get("POS")
        mm = self._width_at(final) * 1000
        if (
            obj == 3
            and abs(final - start) <= _MOVED_COUNTS
            and abs(final - pos) > self.closed_pos / 4
        ):
            raise GripperJobFailed(
                f"{name}: {self.device}: the gripper reported its target (POS {pos}) "
                f"reached, but the fingers stayed at POS {final} ({mm:.0f} mm). Check the "
                "gripper is activated (STA 3) and reports no fault (GET FLT)."
            )
        if closing and obj == 2 and final < self.closed_pos:
            message = f"holding an object: the fingers stopped at {mm:.1f} mm"
        elif closing and obj in (2, 3):
            message = f"closed with nothing between the fingers ({mm:.1f} mm)"
        elif obj == 3:
            message = f"at target ({mm:.1f} mm)"
        else:
            message = f"stopped on contact at {mm:.1f} mm (OBJ {obj})"
        ctx.report(1.0, message)
        return obj

    def open(self, speed: float | None = None, force: float | None = None) -> Job:
        return self._move(0, speed, force, "open gripper")

    def close(self, speed: float | None = None, force: float | None = None) -> Job:
        return self._move(self.closed_pos, speed, force, "close gripper")


def _remaining(deadline: float) -> float:
    """Seconds left before ``deadline`` (a monotonic time); TimeoutError when none are."""
    left = deadline - time.monotonic()
    if left <= 0:
        raise TimeoutError("no time left before the command's deadline")
    return left

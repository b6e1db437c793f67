"""A local TCP server speaking the Robotiq URCap protocol, for the gripper driver's tests.

It keeps the registers the way the URCap reports them: ``GET POS`` is the fingers' actual
position, ``GET PRE`` the echo of the last requested one, ``GET OBJ`` 0 while moving, then
1/2 on contact or 3 at the target. Each connection is served on its own thread, so a
connection held up by a misbehaving reply never delays the next one. Subclasses misbehave
by overriding :meth:`FakeURCap.respond`.
"""

from __future__ import annotations

import socket
import threading
import time


class FakeURCap:
    """The URCap socket on 127.0.0.1 (a free port): SET answered ``ack``, GET ``VAR VALUE``.

    ``object_at``: a close stops there on contact (OBJ 2); None, nothing between the fingers.
    ``drop_after``: the connection is closed, unanswered, on that (1-based) command.
    ``lag_s``: for this long after a move is commanded, GETs still report the previous
    move's PRE, POS and OBJ (the gripper has not taken the request yet).
    ``move_s``: then OBJ is 0 (moving) for this long; ``math.inf``: the fingers never arrive.
    ``moves``: False, the fingers never move though the gripper reports the target reached.
    ``closed_obj``: the OBJ reported when a close reaches the target with nothing in between.
    ``activates``: False, STA never reaches 3 after ``SET ACT 1``.
    """

    def __init__(
        self,
        object_at: int | None = None,
        drop_after: int | None = None,
        *,
        lag_s: float = 0.0,
        move_s: float = 0.0,
        moves: bool = True,
        closed_obj: int = 3,
        activates: bool = True,
    ) -> None:
        self.vars = {"ACT": 0, "GTO": 0, "POS": 0, "SPE": 0, "FOR": 0, "OBJ": 3, "STA": 0}
        self.vars |= {"PRE": 0, "FLT": 0}
        self.object_at, self.drop_after = object_at, drop_after
        self.lag_s, self.move_s, self.moves = lag_s, move_s, moves
        self.closed_obj, self.activates = closed_obj, activates
        self.actual = 0  # the fingers' position, 0 open .. 255 closed
        self._motion: tuple[float, int, int, int] | None = None  # t0, target, final pos, OBJ
        self.commands: list[str] = []
        self.connections = 0
        self._lock = threading.Lock()
        self.sock = socket.socket()
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(8)
        self.port = self.sock.getsockname()[1]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._accept, daemon=True)
        self.thread.start()

    # --- serving -------------------------------------------------------------------------
    def _accept(self) -> None:
        self.sock.settimeout(0.05)
        while not self.stop.is_set():
            try:
                conn, _ = self.sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            self.connections += 1
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        with conn:
            buf = b""
            conn.settimeout(0.05)
            while not self.stop.is_set():
                try:
                    data = conn.recv(256)
                except TimeoutError:
                    continue
                except OSError:
                    return
                if not data:
                    return
                buf += data
                while b"\n" in buf:
                    raw, buf = buf.split(b"\n", 1)
                    line = raw.decode().strip()
                    with self._lock:
                        self.commands.append(line)
                        n = len(self.commands)
                    if self.drop_after is not None and n == self.drop_after:
                        self.drop_after = None
                        return
                    try:
                        if not self.respond(conn, line):
                            return
                    except OSError:
                        return

    def respond(self, conn: socket.socket, line: str) -> bool:
        """Answer one command on ``conn``; False ends the connection. Overridden to misbehave."""
        reply = self.handle(line)
        if reply is not None:
            conn.sendall((reply + "\n").encode())
        return True

    # --- the gripper ---------------------------------------------------------------------
    def handle(self, line: str) -> str | None:
        """The URCap's answer to one command line (None: no answer)."""
        parts = line.split()
        if len(parts) == 3 and parts[0] == "SET":
            var, value = parts[1], int(parts[2])
            self._settle()
            self.vars[var] = value
            if var == "ACT" and value == 1:
                self.vars["STA"] = 3 if self.activates else 1
            if var == "GTO" and value == 0:
                self._motion = None  # the fingers stop where they are
            if (var == "GTO" and value == 1) or (var == "POS" and self.vars["GTO"] == 1):
                self._start_motion(self.vars["POS"])
            return "ack"
        if len(parts) == 2 and parts[0] == "GET":
            return f"{parts[1]} {self._read(parts[1])}"
        return None

    def _start_motion(self, target: int) -> None:
        if not self.moves:
            final, obj = self.actual, 3
        elif self.object_at is not None and target > self.object_at >= self.actual:
            final, obj = self.object_at, 2
        else:
            final, obj = target, self.closed_obj if target > self.actual else 3
        self._motion = (time.monotonic(), target, final, obj)

    def _settle(self) -> None:
        """Apply a finished motion to the registers."""
        if self._motion is None:
            return
        t0, target, final, obj = self._motion
        if time.monotonic() >= t0 + self.lag_s + self.move_s:
            self.actual, self.vars["PRE"], self.vars["OBJ"] = final, target, obj
            self._motion = None

    def _read(self, var: str) -> int:
        self._settle()
        if self._motion is not None:
            t0, target, _, _ = self._motion
            if time.monotonic() >= t0 + self.lag_s:  # taken the request, moving
                if var == "PRE":
                    return target
                if var == "OBJ":
                    return 0
        if var == "POS":
            return self.actual
        return self.vars.get(var, 0)

    def close(self) -> None:
        self.stop.set()
        self.sock.close()

"""The Robotiq driver against URCap sockets that misbehave: every fault is a DriverError naming
the device, the command and what to check, within the command's deadline; a move's faults
fail its job cleanly, and an empty close is never reported as holding."""

from __future__ import annotations

import math
import socket
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from fake_urcap import FakeURCap

from pogs_bt.behaviors.motion import _GripperJob
from pogs_bt.errors import DriverError
from pogs_bt.jobs import JobFailed, JobState, ThreadJob
from pogs_bt.motion.gripper import RobotiqGripper

# what one misbehaviour does with a command: True (answered, keep the connection),
# False (end the connection) or None (answer it as the URCap would)
Rule = Callable[[socket.socket, str], bool | None]

MARGIN_S = 0.3  # scheduling slack on top of a deadline (2 shared cores)


class HostileURCap(FakeURCap):
    """A FakeURCap whose ``rule`` answers the commands it picks, the rest as the URCap would."""

    def __init__(self, rule: Rule | None = None, **kwargs: Any) -> None:
        self.rule = rule
        super().__init__(**kwargs)

    def respond(self, conn: socket.socket, line: str) -> bool:
        verdict = self.rule(conn, line) if self.rule is not None else None
        return super().respond(conn, line) if verdict is None else verdict


@pytest.fixture
def serve() -> Iterator[Callable[..., HostileURCap]]:
    """Start URCap servers for one test; they are all closed at its end."""
    servers: list[HostileURCap] = []

    def start(rule: Rule | None = None, **kwargs: Any) -> HostileURCap:
        servers.append(HostileURCap(rule, **kwargs))
        return servers[-1]

    yield start
    for server in servers:
        server.close()


def gripper(server: FakeURCap, timeout_s: float = 0.5, **kwargs: float) -> RobotiqGripper:
    """The driver for ``server``, with a short per-command deadline so faults show quickly."""
    return RobotiqGripper("127.0.0.1", server.port, timeout_s=timeout_s, **kwargs)


def driver_error(server: FakeURCap, call: Callable[[], object], within_s: float) -> str:
    """Run ``call``, which must raise a DriverError naming the server within ``within_s``."""
    t0 = time.monotonic()
    with pytest.raises(DriverError) as info:
        call()
    elapsed = time.monotonic() - t0
    message = str(info.value)
    assert f"Robotiq gripper at 127.0.0.1:{server.port}" in message
    assert elapsed < within_s, f"took {elapsed:.2f} s: {message}"
    return message


def run_job(job: ThreadJob, within_s: float) -> float:
    """Start ``job`` and wait for it to end; the seconds it took."""
    t0 = time.monotonic()
    job.start()
    assert job.join(within_s), f"{job.name} still running after {within_s} s"
    return time.monotonic() - t0


def on(command: str, send: bytes | None, keep: bool = True) -> Rule:
    """A rule answering ``command`` with the raw bytes ``send`` (None: nothing)."""

    def rule(conn: socket.socket, line: str) -> bool | None:
        if line != command:
            return None
        if send is not None:
            conn.sendall(send)
        return keep

    return rule


# --- replies that are not the answer ------------------------------------------------------------


def test_robotiq_non_ascii_reply_is_a_driver_error_and_the_connection_is_reopened(serve):
    server = serve(on("GET STA", b"STA \xff\xfe\n"))
    g = gripper(server)
    message = driver_error(server, lambda: g.get("STA"), within_s=0.5)
    assert "'GET STA' failed" in message and "not a line of printable ASCII" in message
    assert "URCap's socket (port 63352)" in message  # what to check
    assert g.get("OBJ") == 3
    assert server.connections == 2  # the next command came on a new connection


def test_robotiq_a_reply_trickling_without_end_of_line_hits_the_command_deadline(serve):
    def trickle(conn: socket.socket, line: str) -> bool | None:
        if line != "GET STA":
            return None
        end = time.monotonic() + 2.0  # a byte every 50 ms: each recv alone would never wait long
        while time.monotonic() < end:
            conn.sendall(b"S")
            time.sleep(0.05)
        return False

    server = serve(trickle)
    g = gripper(server, timeout_s=0.5)
    t0 = time.monotonic()
    message = driver_error(server, lambda: g.get("STA"), within_s=0.5 + MARGIN_S)
    assert time.monotonic() - t0 >= 0.45  # the deadline, not the first quiet recv
    assert "no complete reply within 0.5 s (received b'SSS" in message
    assert "URCap is running" in message


def test_robotiq_endless_garbage_is_refused_as_an_oversized_reply(serve):
    def flood(conn: socket.socket, line: str) -> bool | None:
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            conn.sendall(b"x" * 1024)
        return False

    server = serve(flood)
    g = gripper(server, timeout_s=2.0)
    message = driver_error(server, lambda: g.get("STA"), within_s=0.5)  # well before 2 s
    assert "passed 64 bytes with no end of line (b'xxxx" in message


def test_robotiq_a_get_answered_for_another_register_is_out_of_step(serve):
    answered: list[str] = []

    def stale_once(conn: socket.socket, line: str) -> bool | None:
        if line == "GET OBJ" and not answered:
            answered.append(line)
            conn.sendall(b"STA 3\n")  # the answer to an earlier command, one behind
            return True
        return None

    server = serve(stale_once)
    g = gripper(server)
    message = driver_error(server, lambda: g.get("OBJ"), within_s=0.5)
    assert "'GET OBJ' failed: answered 'STA 3', the reply to another command" in message
    assert g.get("OBJ") == 3 and server.connections == 2


def test_robotiq_a_late_reply_is_never_taken_for_the_next_commands_answer(serve):
    def late(conn: socket.socket, line: str) -> bool | None:
        if line == "GET STA":
            time.sleep(0.5)  # after the driver gave up on it
            conn.sendall(b"STA 0\n")
            return True
        return None

    server = serve(late)
    g = gripper(server, timeout_s=0.2)
    message = driver_error(server, lambda: g.get("STA"), within_s=0.2 + MARGIN_S)
    assert "no complete reply within 0.2 s" in message
    assert g.get("OBJ") == 3  # not the late 'STA 0', and not an out-of-step error
    assert server.commands.count("GET STA") == 1  # a timeout is not retried past the deadline


def test_robotiq_a_get_value_out_of_range_is_malformed(serve):
    server = serve(on("GET POS", b"POS 300\n"))
    g = gripper(server)
    message = driver_error(server, g.width, within_s=0.5)
    assert "answered 'POS 300', not 'POS <0..255>'" in message


def test_robotiq_a_connection_closed_mid_reply_is_retried_once_then_reported(serve):
    server = serve(on("GET STA", b"ST", keep=False))
    g = gripper(server)
    message = driver_error(server, lambda: g.get("STA"), within_s=0.5)
    assert "closed the connection mid-reply (after b'ST') (on a new connection too)" in message
    assert "cable connected" in message
    assert server.connections == 2


def test_robotiq_a_set_answered_with_anything_but_ack_fails(serve):
    server = serve(on("SET ACT 1", b"nak\n"))
    g = gripper(server)
    message = driver_error(server, lambda: g.set("ACT", 1), within_s=0.5)
    assert "'SET ACT 1' failed: answered 'nak', not 'ack'" in message
    assert "GET FLT" in message
    g.set("GTO", 0)
    assert server.connections == 2


def test_robotiq_a_silent_peer_fails_within_one_deadline(serve):
    silent = socket.socket()
    silent.bind(("127.0.0.1", 0))
    silent.listen(1)
    try:
        g = RobotiqGripper("127.0.0.1", silent.getsockname()[1], timeout_s=0.3)
        t0 = time.monotonic()
        with pytest.raises(DriverError, match=r"'GET STA' failed: no complete reply within 0.3 s"):
            g.get("STA")
        assert time.monotonic() - t0 < 0.3 + MARGIN_S  # one deadline for the whole command
    finally:
        silent.close()


# --- activation and moves -------------------------------------------------------------------


def test_robotiq_activation_that_never_reaches_sta_3_fails_at_its_deadline(serve):
    server = serve(activates=False)
    g = gripper(server)
    t0 = time.monotonic()
    message = driver_error(server, lambda: g.activate(timeout_s=0.3), within_s=0.3 + MARGIN_S)
    assert time.monotonic() - t0 >= 0.3
    assert "did not finish activating within 0.3 s (STA 1; 3 is active)" in message


def test_robotiq_a_move_whose_fingers_never_stop_fails_at_motion_timeout_and_stops_them(serve):
    server = serve(move_s=math.inf)
    g = gripper(server, motion_timeout_s=0.3)
    job = g.close()
    elapsed = run_job(job, within_s=3.0)
    assert 0.3 <= elapsed < 0.3 + MARGIN_S
    assert job.state is JobState.FAILED
    assert "after 0.3 s the move was still moving (OBJ 0), so they were stopped" in job.message
    assert isinstance(job.error, DriverError) and job.error_trace == ""  # a failure, no crash
    assert server.commands.index("SET GTO 0") > server.commands.index("SET GTO 1")


def test_robotiq_cancelling_a_move_stops_the_fingers_promptly(serve):
    server = serve(move_s=math.inf)
    g = gripper(server, motion_timeout_s=5.0)
    job = g.close()
    job.start()
    t0 = time.monotonic()
    while "SET GTO 1" not in server.commands:
        assert time.monotonic() - t0 < 2.0, "the move was never commanded"
        time.sleep(0.01)
    time.sleep(0.1)
    t0 = time.monotonic()
    job.cancel()
    assert job.join(1.0)
    assert time.monotonic() - t0 < 0.3
    assert job.state is JobState.CANCELLED
    assert server.commands[-1] == "SET GTO 0"


def test_robotiq_a_device_fault_during_a_move_fails_its_job_without_a_traceback(serve):
    server = serve(on("GET OBJ", b"\x00\x01\n"))
    g = gripper(server)
    job = g.close()
    run_job(job, within_s=2.0)
    assert job.state is JobState.FAILED
    assert isinstance(job.error, DriverError) and isinstance(job.error, JobFailed)
    assert job.error_trace == ""
    assert job.message.startswith("close gripper: Robotiq gripper at 127.0.0.1:")
    assert "'GET OBJ' failed" in job.message


# --- what a close reports ----------------------------------------------------------------------


def test_robotiq_an_empty_close_is_reported_as_not_holding_with_width_zero(serve):
    server = serve()
    g = gripper(server)
    job = g.close()
    run_job(job, within_s=2.0)
    assert job.state is JobState.SUCCEEDED, job.message
    assert job.message == "closed with nothing between the fingers (0.0 mm)"
    assert not g.object_detected()
    assert g.width() == pytest.approx(0.0, abs=1e-6)
    checked = _GripperJob(g.close(), g, "object")  # the gripper behaviour's check of the hold
    checked.start()
    t0 = time.monotonic()
    while checked.poll_at(0.0) is JobState.RUNNING:
        assert time.monotonic() - t0 < 2.0
        time.sleep(0.01)
    assert checked.state is JobState.FAILED
    assert checked.message == "gripper closed to 0.0 mm: nothing held"


def test_robotiq_contact_reported_at_fully_closed_is_not_holding(serve):
    server = serve(closed_obj=2)  # OBJ 2 with the fingers at the closed position
    g = gripper(server)
    job = g.close()
    run_job(job, within_s=2.0)
    assert job.state is JobState.SUCCEEDED
    assert "nothing between the fingers" in job.message
    assert not g.object_detected()


def test_robotiq_a_close_waits_for_the_gripper_to_take_the_request_before_reading_its_status(serve):
    # for 0.2 s after the request, PRE/POS/OBJ still describe the previous open (OBJ 3, at
    # target): read then, the close would end at once with the fingers still open
    server = serve(lag_s=0.2, move_s=0.1)
    g = gripper(server)
    job = g.close()
    elapsed = run_job(job, within_s=3.0)
    assert job.state is JobState.SUCCEEDED, job.message
    assert elapsed >= 0.3
    assert g.width() == pytest.approx(0.0, abs=1e-6) and not g.object_detected()
    server.lag_s = 0.0
    job = g.open()
    run_job(job, within_s=2.0)
    server.object_at, server.lag_s = 128, 0.2
    job = g.close()
    run_job(job, within_s=3.0)
    assert job.message == "holding an object: the fingers stopped at 42.3 mm"
    assert g.object_detected()
    assert g.width() == pytest.approx(0.085 * (1 - 128 / 255))


def test_robotiq_a_close_reported_done_while_the_fingers_never_moved_fails(serve):
    server = serve(moves=False)
    g = gripper(server)
    job = g.close()
    run_job(job, within_s=2.0)
    assert job.state is JobState.FAILED
    assert "reported its target (POS 255) reached, but the fingers stayed at POS 0 (85 mm)" in (
        job.message
    )
    assert not g.object_detected()

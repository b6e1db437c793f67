"""The held object's warm start for the tracker's next frame.

A held object moves with the arm. Its last tracked pose is carried by the arm's motion
since that frame (``T_tcp_now @ inv(T_tcp_then) @ T_tracked``), not reset to the grip
recorded at the grasp: a tool turned in the hand stays turned in the warm start, so the
tracker follows a turn over frames instead of restarting from the old grip every frame.
Lost, not yet tracked, or carried out of the grip (:func:`grip_offset` past the slip or
tilt allowed), the warm start is the recorded grip: the fingers cannot let a tool go
that far, and an estimate left to drift off a held tool does not come back.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from pogs_bt.perception.tracking.track import LOST, Hint


def grip_offset(
    T_world_obj: np.ndarray, T_world_tcp: np.ndarray, T_tcp_obj: np.ndarray
) -> tuple[float, float]:
    """How far the fingers at ``T_world_tcp`` are from holding the object at
    ``T_world_obj`` as the grasp holds it (``T_tcp_obj``): the TCP's distance (m) from
    where the grasp has it in the object, and the grip axis' tilt (deg) there.

    A tool turns in the fingers about the grip axis (TCP y) through the TCP, which
    changes neither; it may slide and tilt a little. Much more is the estimate, not the
    tool."""
    T_obj_tcp_now = np.linalg.inv(T_world_obj) @ T_world_tcp
    T_obj_tcp_grasp = np.linalg.inv(T_tcp_obj)
    slip = float(np.linalg.norm(T_obj_tcp_now[:3, 3] - T_obj_tcp_grasp[:3, 3]))
    a, b = T_obj_tcp_now[:3, 1], T_obj_tcp_grasp[:3, 1]
    # atan2, not acos: exact near zero, where acos turns rounding into a visible angle;
    # the fingers close on either side, so the axis may read either way round
    return slip, math.degrees(math.atan2(float(np.linalg.norm(np.cross(a, b))), abs(float(a @ b))))


class HeldWarmStart:
    """The held object's warm start, frame to frame (see the module docstring)."""

    def __init__(self) -> None:
        self._then: tuple[str, np.ndarray] | None = None  # (held name, TCP at last hint)
        self._in_grip = True  # the last carried estimate was in the grip
        self.regrips = 0  # warm starts put back to the grasp's grip

    def forget(self) -> None:
        """Nothing is held: the next hold starts from its grip."""
        self._then = None

    def hint(
        self,
        name: str,
        T_tcp_obj: np.ndarray,
        T_world_tcp: np.ndarray,
        track: Any | None,
        grip_slip: float,
        grip_tilt_deg: float,
    ) -> tuple[Hint, dict[str, float] | None]:
        """The warm start of ``name`` held as ``T_tcp_obj`` with the TCP at
        ``T_world_tcp`` now, from its ``track`` (None where it has none), and, where the
        carried estimate has just left the grip (``grip_slip`` m, ``grip_tilt_deg``),
        how far (``slip_m``, ``tilt_deg``). The hint carries the grip axis (TCP y through
        the TCP): the one axis a tool can turn about in the fingers."""
        hint, left = T_world_tcp @ T_tcp_obj, None
        then = self._then
        if track is not None and then is not None and then[0] == name and track.state != LOST:
            carried = T_world_tcp @ np.linalg.inv(then[1]) @ track.T_world_obj
            slip, tilt = grip_offset(carried, T_world_tcp, T_tcp_obj)
            if slip <= grip_slip and tilt <= grip_tilt_deg:
                hint = carried
            else:
                self.regrips += 1
                if self._in_grip:
                    left = {"slip_m": round(slip, 4), "tilt_deg": round(tilt, 1)}
            self._in_grip = hint is carried
        self._then = (name, T_world_tcp)
        pivot, axis = T_world_tcp[:3, 3].copy(), T_world_tcp[:3, 1].copy()
        return Hint(hint, pivot=pivot, axis=axis), left

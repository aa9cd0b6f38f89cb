"""A short-lived map of the surfaces the forward radar saw, in the local NED frame.

The three-sector policy sees only what is ahead (+-45 deg, <= 1 m): an obstacle the vehicle
turns or slides beside is out of view before it is passed. :class:`ObstacleMap` keeps the
returns of blocked sectors (:meth:`~onboard_agent.dsp.capon.CaponProcessor.returns`) placed
with the vehicle's estimated pose (PX4's LOCAL_POSITION_NED and yaw) on a ``cell_m`` grid for
``memory_s``, and answers whether a horizontal motion would sweep through one of them
(:meth:`ObstacleMap.ahead`): a point counts when it lies 0 .. ``reach_m`` along the motion
and less than ``half_width_m`` across it, distances from the vehicle's centre. The pose
estimate drifts slowly (flow-integrated), so the memory is seconds, not a map of the room.
"""

from __future__ import annotations

import math
import threading

import numpy as np

Pose2D = tuple[float, float, float]
"""Vehicle north (m), east (m), yaw (rad, 0 = north, + = clockwise seen from above)."""


class ObstacleMap:
    """Remembered surface points (NED, m) with the clock time each was last seen (thread-safe)."""

    def __init__(self, memory_s: float, cell_m: float = 0.05) -> None:
        self.memory_s = memory_s
        self.cell_m = cell_m
        self._cells: dict[tuple[int, int], float] = {}
        self._lock = threading.Lock()

    def add(self, t: float, points_frd: np.ndarray, pose: Pose2D) -> None:
        """Remember ``points_frd`` ((K, 2) forward, right m in the body frame) seen at clock
        time ``t`` (s) from ``pose``; forget cells older than ``memory_s``."""
        north, east, yaw = pose
        c, s = math.cos(yaw), math.sin(yaw)
        f, r = points_frd[:, 0], points_frd[:, 1]
        n = north + c * f - s * r
        e = east + s * f + c * r
        keys = zip(np.round(n / self.cell_m).astype(int).tolist(),
                   np.round(e / self.cell_m).astype(int).tolist(), strict=True)
        with self._lock:
            for k in keys:
                self._cells[k] = t
            old = [k for k, seen in self._cells.items() if t - seen > self.memory_s]
            for k in old:
                del self._cells[k]

    def points(self, now: float) -> np.ndarray:
        """(K, 2) north, east (m) of the cells seen within ``memory_s`` of ``now``."""
        with self._lock:
            keep = [k for k, seen in self._cells.items() if now - seen <= self.memory_s]
        return np.asarray(keep, dtype=np.float64).reshape(-1, 2) * self.cell_m

    def ahead(self, now: float, pose: Pose2D, direction_frd: tuple[float, float],
              reach_m: float, half_width_m: float, view: tuple[float, float] | None = None
              ) -> float:
        """Signed across-track offset (m, + = right of the motion) of the nearest remembered
        point in the swept strip of a body-frame motion ``direction_frd`` (forward, right;
        any length > 0), or NaN when the strip is free. ``view`` = (half-angle rad, near m):
        points the radar sees now (within the half-angle of the nose, at least near m away)
        are left to the live sectors and do not count."""
        norm = math.hypot(*direction_frd)
        pts = self.points(now)
        if norm == 0 or pts.size == 0:
            return math.nan
        north, east, yaw = pose
        dn, de = pts[:, 0] - north, pts[:, 1] - east
        if view is not None:
            bearing = np.angle(np.exp(1j * (np.arctan2(de, dn) - yaw)))
            seen = (np.abs(bearing) <= view[0]) & (np.hypot(dn, de) >= view[1])
            dn, de = dn[~seen], de[~seen]
        heading = yaw + math.atan2(direction_frd[1], direction_frd[0])
        c, s = math.cos(heading), math.sin(heading)
        along = c * dn + s * de
        across = -s * dn + c * de
        inside = (along >= 0) & (along <= reach_m) & (np.abs(across) < half_width_m)
        if not inside.any():
            return math.nan
        k = int(np.argmin(np.where(inside, along, np.inf)))
        return float(across[k])

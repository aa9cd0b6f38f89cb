"""The agent's own statistics: pipeline counters and per-stage times of the downward updates.

:class:`Counters` are monotonic and reported to the station; :class:`StageTimes` keeps the
stage durations (ms) of the newest updates in preallocated memory for the latency reports.
"""

from __future__ import annotations

import math
import time
from collections.abc import Hashable
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Counters:
    """Monotonic counters of the pipelines (reported to the station)."""

    values: dict[str, int] = field(default_factory=lambda: dict.fromkeys(
        ("down_frames", "down_updates", "down_valid", "down_late", "down_gappy",
         "down_unhealthy", "down_silent", "front_frames", "front_updates", "front_late",
         "front_unhealthy", "front_silent",
         "flow_sent", "switches", "switch_failures", "commands", "commands_refused"), 0))

    def inc(self, key: str, n: int = 1) -> None:
        self.values[key] = self.values.get(key, 0) + n


DOWN_STAGES: tuple[str, ...] = ("hand-over", "assembly+record", "dsp", "inference", "quality",
                                "flow+send")
"""Stages of a downward update, in order: receiver -> downward thread, cube assembly and the
recording offer, FIFO + DSP, flow model, baseline + quality, MAVLink send."""


class StageTimes:
    """Stage durations (ms) of the newest ``capacity`` downward updates (preallocated, so a
    long flight does not grow memory). A stage an update skipped (no inference while the FIFO
    fills) is NaN and its time counts in the next stage."""

    def __init__(self, capacity: int) -> None:
        self._ms = np.full((capacity, len(DOWN_STAGES)), np.nan, dtype=np.float32)
        self._n = 0

    def add(self, t_frame: float, ends: tuple[float | None, ...]) -> np.ndarray:
        """Record one update from its stage end stamps (perf_counter s); returns its row."""
        row = self._ms[self._n % len(self._ms)]
        prev = t_frame
        for i, t in enumerate(ends):
            if t is None:
                row[i] = np.nan
            else:
                row[i] = (t - prev) * 1e3
                prev = t
        self._n += 1
        return row

    def percentiles(self, last: int, q: tuple[float, ...] = (50.0, 99.0)
                    ) -> dict[str, tuple[float, ...]]:
        """Per stage, the ``q`` percentiles (ms) over the newest ``last`` updates."""
        n = min(last, self._n, len(self._ms))
        if n == 0:
            return {}
        idx = (self._n - 1 - np.arange(n)) % len(self._ms)
        rows = self._ms[idx]
        out = {}
        for i, name in enumerate(DOWN_STAGES):
            col = rows[:, i][np.isfinite(rows[:, i])]
            if col.size:
                out[name] = tuple(float(v) for v in np.percentile(col, q))
        return out


def latency_summary(latencies_ms: object) -> dict[str, float]:
    """p50 / p99 / max (ms) and the count of end-to-end latencies; {} without any."""
    lat = np.asarray(latencies_ms)
    if lat.size == 0:
        return {}
    return {"p50_ms": float(np.percentile(lat, 50)), "p99_ms": float(np.percentile(lat, 99)),
            "max_ms": float(lat.max()), "updates": float(lat.size)}


class Throttle:
    """At most one report per ``period_s`` per key (the counters have them all)."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self._last: dict[Hashable, float] = {}

    def ready(self, key: Hashable) -> bool:
        now = time.monotonic()
        if now - self._last.get(key, -math.inf) < self.period_s:
            return False
        self._last[key] = now
        return True


def health_text(role: str, kind: str, reason: str) -> str:
    """A frame refused by the input-health check (saturation, interference, frozen data)."""
    sent = ("flow quality 0 to PX4" if role == "down"
            else "obstacle sectors unknown (avoidance treats them as blocked)")
    return f"{kind}: {reason}; {sent}"


def late_text(latency: float, period: float, stage_ms: np.ndarray) -> str:
    """Where a late downward update (``latency`` s > ``period`` s) spent its time."""
    parts = [f"{name} {ms:.1f}" for name, ms in zip(DOWN_STAGES, stage_ms, strict=True)
             if math.isfinite(ms)]
    return (f"late update: {latency * 1e3:.1f} ms (period {period * 1e3:.0f} ms): "
            + ", ".join(parts) + " ms")

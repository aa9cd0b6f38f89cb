"""Station-side recordings: rerun ``.rrd`` files with heatmaps, scalars, poses, events and
commands of every vehicle on one ``time`` timeline (Unix seconds of the vehicle's clock;
commands use the station clock).

Entity paths: ``/vehicles/<id>/flow/<vx|vy|flow_x|flow_y|altitude|quality>``,
``/vehicles/<id>/obstacles/<p_left|p_center|p_right>``, ``/vehicles/<id>/heatmaps/<down_x|
down_y|front>`` (``Image``, luminance), ``/vehicles/<id>/timings/<pipeline>/<stage>``,
``/vehicles/<id>/state/<armed|battery_v>``, ``/vehicles/<id>/events`` and ``/commands``
(``TextLog``), ``/world/<id>/<estimate|truth>`` (``Transform3D`` + ``Points3D``).

All logging happens on one worker thread (rerun's ``set_time`` is thread-local); the server
loop only offers items. The file is written as it goes, so a crash loses at most the last
batch, and a stopped recording is flushed and closed.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass
from pathlib import Path

import rerun as rr

from onboard_agent.background import Worker
from onboard_agent.heatmap_frame import Heatmap
from onboard_agent.names import NAME_RULE, is_name
from onboard_agent.protocol import (
    Avoidance,
    Event,
    Flow,
    Obstacles,
    Pose,
    Telemetry,
    Timings,
    VehicleState,
)

_LEVELS = {
    "debug": "DEBUG",
    "info": "INFO",
    "warning": "WARN",
    "error": "ERROR",
    "critical": "CRITICAL",
}


@dataclass(frozen=True)
class CommandRecord:
    """A command sent or its ack, for the recording's command log."""

    t: float
    text: str
    ok: bool | None


Recordable = (
    Heatmap | Flow | Obstacles | Timings | VehicleState | Pose | Event | Avoidance | CommandRecord
)
RECORDED = (Heatmap, Flow, Obstacles, Timings, VehicleState, Pose, Event, Avoidance, CommandRecord)


@dataclass(frozen=True)
class RecordingInfo:
    name: str
    size_bytes: int
    modified: float
    active: bool


class Recorder:
    """Start/stop ``.rrd`` sessions in ``directory``; at most one is active."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self._lock = threading.Lock()
        self._active: str | None = None
        self._stream: rr.RecordingStream | None = None
        self._worker: Worker[tuple[str, Recordable] | _Control] = Worker(
            "rerun-recorder", self._handle, maxlen=4096
        )

    @property
    def active(self) -> str | None:
        return self._active

    @property
    def dropped(self) -> int:
        return self._worker.dropped

    def start(self, name: str | None = None) -> str:
        """Begin a recording; returns its name. ValueError for a bad name or a busy recorder."""
        name = name or time.strftime("gs-%Y%m%d-%H%M%S")
        if not is_name(name):
            raise ValueError(f"recording name {name[:80]!r}: use {NAME_RULE}")
        with self._lock:
            if self._active is not None:
                raise ValueError(f"recording {self._active!r} is already running; stop it first")
            if self.path(name).exists():
                raise ValueError(f"recording {name!r} already exists")
            self._active = name
        self.directory.mkdir(parents=True, exist_ok=True)
        self._worker.offer(_Control("start", name))
        return name

    def stop(self) -> str | None:
        """Stop the active recording (flushing it to disk); returns its name or None."""
        with self._lock:
            name, self._active = self._active, None
        if name is not None:
            self._worker.offer(_Control("stop", name))
            self._worker.drain()
        return name

    def offer(self, vehicle_id: str, item: Telemetry | Heatmap | CommandRecord) -> None:
        """Record ``item`` if a recording is running and it is recorded; never blocks."""
        if self._active is not None and isinstance(item, RECORDED):
            self._worker.offer((vehicle_id, item))

    def close(self) -> None:
        self.stop()
        self._worker.close()

    def path(self, name: str) -> Path:
        if not is_name(name):
            raise ValueError(f"recording name {name[:80]!r}: use {NAME_RULE}")
        return self.directory / f"{name}.rrd"

    def list(self) -> list[RecordingInfo]:
        if not self.directory.exists():
            return []
        out = []
        for p in sorted(self.directory.glob("*.rrd")):
            if not is_name(p.stem):
                continue
            st = p.stat()
            out.append(RecordingInfo(p.stem, st.st_size, st.st_mtime, p.stem == self._active))
        return out

    # ---- worker thread ------------------------------------------------------------------
    def _handle(self, item: tuple[str, Recordable] | _Control) -> None:
        if isinstance(item, _Control):
            if item.action == "start":
                rec = rr.RecordingStream("batmobility_groundstation", recording_id=item.name)
                rec.save(self.path(item.name))
                rec.log("/world", rr.ViewCoordinates.RIGHT_HAND_Z_DOWN, static=True)
                self._stream = rec
            elif self._stream is not None:
                self._stream.flush(timeout_sec=5.0)
                self._stream.disconnect()
                self._stream = None
            return
        if self._stream is not None:
            _log(self._stream, *item)


@dataclass(frozen=True)
class _Control:
    action: str
    name: str


def _log(rec: rr.RecordingStream, vid: str, item: Recordable) -> None:
    base = f"/vehicles/{vid}"
    rec.set_time("time", timestamp=item.t)
    if isinstance(item, Heatmap):
        rec.log(f"{base}/heatmaps/{item.kind.name.lower()}", rr.Image(item.pixels, color_model="L"))
    elif isinstance(item, Flow):
        for k in ("vx", "vy", "flow_x", "flow_y", "altitude", "quality"):
            rec.log(f"{base}/flow/{k}", rr.Scalars(float(getattr(item, k))))
    elif isinstance(item, Obstacles):
        for k in ("p_left", "p_center", "p_right"):
            rec.log(f"{base}/obstacles/{k}", rr.Scalars(getattr(item, k)))
    elif isinstance(item, Timings):
        for stage, ms in item.stages_ms.items():
            rec.log(f"{base}/timings/{item.pipeline}/{stage}", rr.Scalars(ms))
    elif isinstance(item, VehicleState):
        rec.log(f"{base}/state/armed", rr.Scalars(float(item.armed)))
        if item.battery is not None:
            rec.log(f"{base}/state/battery_v", rr.Scalars(item.battery.voltage_v))
    elif isinstance(item, Pose):
        w, x, y, z = item.q_wxyz
        path = f"/world/{vid}/{item.source}"
        rec.log(
            path,
            rr.Transform3D(translation=item.position, quaternion=rr.Quaternion(xyzw=[x, y, z, w])),
        )
        rec.log(f"{path}/position", rr.Points3D([item.position], radii=0.05))
    elif isinstance(item, Event):
        text = f"[{item.source}] {item.text}"
        rec.log(f"{base}/events", rr.TextLog(text, level=_LEVELS[item.level]))
    elif isinstance(item, Avoidance):
        text = f"[avoidance] {item.action}: {item.reason}"
        rec.log(f"{base}/events", rr.TextLog(text, level="INFO"))
    elif isinstance(item, CommandRecord):
        level = "WARN" if item.ok is False else "INFO"
        rec.log(f"{base}/commands", rr.TextLog(item.text, level=level))

"""Recording any radar source: into a capture folder (architecture.md 4.3) or a ROS bag."""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from onboard_agent.errors import UserError
from onboard_agent.radar.capture import CaptureMeta, CaptureWriter
from onboard_agent.radar.cube import frame_end_time_s
from onboard_agent.radar.profile import profile_name
from onboard_agent.radar.receiver import RawFrame
from onboard_agent.radar.source import RadarSource

if TYPE_CHECKING:  # rosbags is imported only when a bag is read or written (~0.2 s)
    from onboard_agent.radar.rosbag import BagFormat


def record(
    source: RadarSource,
    out: Path,
    max_frames: int | None = None,
    duration_s: float | None = None,
    notes: str = "",
    on_frame: Callable[[RawFrame], None] | None = None,
) -> CaptureWriter:
    """Record ``source`` into capture folder ``out`` until it ends, ``max_frames`` or
    ``duration_s`` of frame time; returns the closed writer (its ``frames`` count)."""
    meta = CaptureMeta.model_validate(
        {"board": source.radar.board, "role": source.role,
         "profile": profile_name(source.profile),
         "notes": notes, "source": source.url}
    )
    writer = CaptureWriter(out, source.cfg_text, meta)
    try:
        for raw in source.raw_frames():
            if duration_s is not None and frame_end_time_s(source.radar, raw.index) > duration_s:
                break
            writer.write(raw.data, raw.zero_filled_bytes > 0)
            if on_frame is not None:
                on_frame(raw)
            if max_frames is not None and writer.frames >= max_frames:
                break
    finally:
        writer.close(source.stats())
    return writer


def record_bag(
    source: RadarSource,
    out: Path,
    fmt: BagFormat,
    max_frames: int | None = None,
    duration_s: float | None = None,
    on_frame: Callable[[RawFrame], None] | None = None,
) -> tuple[int, int]:
    """Record ``source`` as a ROS bag of RadarFrameFull messages (:mod:`.rosbag`), header
    stamps = start wall time + each frame's start (index x framePeriodicity), and the cfg
    beside it (``<out>.cfg`` for ROS 1, ``radar.cfg`` inside a ROS 2 bag folder), where
    ``replay://`` finds it. Frames with zero-filled gaps are left out (they replay as lost
    frames). Returns (frames written, frames left out)."""
    from onboard_agent.radar.rosbag import BagWriter

    t0 = time.time_ns()
    period_ns = source.radar.frame_period_ms * 1e6
    written = skipped = 0
    with BagWriter(out, source.radar, fmt) as bag:
        for raw in source.raw_frames():
            if duration_s is not None and frame_end_time_s(source.radar, raw.index) > duration_s:
                break
            if raw.zero_filled_bytes or not raw.complete:
                skipped += 1
            else:
                bag.write(raw.data, t0 + round(raw.index * period_ns))
                written += 1
            if on_frame is not None:
                on_frame(raw)
            if max_frames is not None and written + skipped >= max_frames:
                break
    cfg = out.with_suffix(".cfg") if fmt == "ros1" else out / "radar.cfg"
    try:
        cfg.write_text(source.cfg_text)
    except OSError as exc:
        raise UserError(f"{cfg}: cannot write the cfg beside the bag: {exc.strerror}") from None
    return written, skipped

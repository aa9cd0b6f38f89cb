"""``batmobility record`` (any radar source -> capture folder) and ``batmobility capture``
(summary of a capture folder, read through the replay source)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Literal

import typer
from tqdm import tqdm

from onboard_agent.errors import UserError
from onboard_agent.radar.capture import CaptureReader
from onboard_agent.radar.recording import record, record_bag
from onboard_agent.sim.radar.source import open_source

SOURCE_HELP = (
    "dca1000://IP[:PORT]?cli=/dev/ttyUSB0&cfg=radar.cfg (or profile=40hz&role=down), "
    "replay://FOLDER, or sim://SCENE?profile=30hz&role=down"
)


def record_command(
    source: Annotated[str, typer.Option("--source", "-s", help=SOURCE_HELP)],
    out: Annotated[Path, typer.Option("--out", "-o", help="new capture folder")],
    frames: Annotated[int | None, typer.Option(min=1, help="stop after N frames")] = None,
    duration: Annotated[
        float | None, typer.Option(min=0.0, help="stop after this much frame time, s")
    ] = None,
    notes: Annotated[str, typer.Option(help="free-form notes for capture.toml")] = "",
    fmt: Annotated[str, typer.Option(
        "--format", help="capture (folder, architecture.md 4.3) | ros1 (.bag) | ros2 (sqlite3 "
                         "bag folder) | mcap (ROS 2 MCAP bag folder): RadarFrameFull messages")
    ] = "capture",
) -> None:
    """Record a radar source into a capture folder (radar.cfg, capture.toml, raw .bin).

    Example: batmobility record --source 'sim://point?profile=40hz&role=down' --out cap1
    --frames 100
    """
    if frames is None and duration is None and not source.startswith("replay://") and (
        "frames=" not in source
    ):
        raise UserError("--frames or --duration is needed for a live source (it never ends)")
    bag_formats: dict[str, Literal["ros1", "sqlite3", "mcap"]] = {
        "ros1": "ros1", "ros2": "sqlite3", "mcap": "mcap"}
    if fmt != "capture" and fmt not in bag_formats:
        raise UserError(f"--format {fmt!r}: must be capture, {', '.join(bag_formats)}")
    if fmt in bag_formats:
        with (open_source(source) as src,
              tqdm(total=frames, unit="frame", desc=f"recording {out}", leave=False) as bar):
            written, skipped = record_bag(src, out, bag_formats[fmt], frames, duration,
                                          on_frame=lambda _f: bar.update())
        print(f"{out}: {written} RadarFrameFull messages ({skipped} frames with gaps left "
              f"out), board {src.radar.board}, role {src.role}")
        return
    with open_source(source) as src:
        bar = tqdm(total=frames, unit="frame", desc=f"recording {out}", leave=False)
        try:
            writer = record(src, out, frames, duration, notes, on_frame=lambda _f: bar.update())
        except KeyboardInterrupt:
            print("stopped: the folder holds every frame written so far")
            return
        finally:
            bar.close()
        stats = src.stats()
    lost = stats.get("lost_packets", 0)
    print(
        f"{out}: {writer.frames} frames ({writer.flagged} with zero-filled gaps"
        f"{f', {lost} packets lost' if stats else ''}), board {src.radar.board}, "
        f"role {src.role}, {src.radar.bytes_per_frame} B/frame"
    )


def capture_command(
    folder: Annotated[Path, typer.Argument(help="capture folder")],
) -> None:
    """Read a capture folder (any iq_layout) and print what it holds."""
    reader = CaptureReader(folder)
    r = reader.radar
    n = flagged = incomplete = 0
    for f in reader.frames():
        n += 1
        flagged += f.has_gaps
        incomplete += not f.complete
    m = reader.meta
    print(f"capture {folder}: board {m.board}, role {m.role}, profile {m.profile or '-'}, "
          f"iq_layout {m.iq_layout}")
    print(f"  {len(reader.files)} raw file(s), {reader.total_bytes} B; {n} frames of "
          f"{r.bytes_per_frame} B ({r.loops_per_frame} loops x {r.num_tx} TX x {r.num_rx} RX x "
          f"{r.samples} samples, {r.adc_format}, {r.adc_bits}-bit)")
    print(f"  {flagged} frames with zero-filled gaps, {incomplete} incomplete; "
          f"{n * r.frame_period_ms / 1000:.2f} s at {r.frame_rate_hz:g} Hz")
    for w in reader.warnings:
        print(f"  warning: {w}")


def register(app: typer.Typer) -> None:
    app.command("record")(record_command)
    app.command("capture")(capture_command)

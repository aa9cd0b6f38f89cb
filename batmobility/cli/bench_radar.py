"""``batmobility bench radar``: DCA1000 receiver cost and sustained loopback throughput."""

from __future__ import annotations

from typing import Annotated

import typer

from batmobility.bench.radar import fastest_profile_mbps, reassembly_timings, sustained
from batmobility.cli.bench import bench_group
from onboard_agent.radar.profile import load_profile

RATE_MULTIPLES = (1.0, 4.0, 10.0, 20.0, 40.0)


def radar_command(
    seconds: Annotated[float, typer.Option(min=0.2, max=60, help="seconds per rate")] = 2.0,
    frames: Annotated[int, typer.Option(min=20, help="frames for the in-process timing")] = 300,
) -> None:
    """Reassembly per frame (median / p99 vs a plain reference) and loopback throughput at
    multiples of the fastest profile's data rate, with loss and CPU per MB."""
    which, rate = fastest_profile_mbps()
    name, role = which.split("/")
    frame_bytes = load_profile(name).radar(role).bytes_per_frame
    ours, ref = reassembly_timings(frame_bytes, frames)
    print(f"fastest stream: {which}, {rate:.1f} Mb/s, {frame_bytes} B/frame")
    print(f"reassembly per frame: ours median {ours.median_ms:.3f} ms p99 {ours.p99_ms:.3f} ms; "
          f"plain reference median {ref.median_ms:.3f} ms p99 {ref.p99_ms:.3f} ms; "
          f"ratio {ours.median_ms / ref.median_ms:.2f}x (median), "
          f"{ours.p99_ms / ref.p99_ms:.2f}x (p99)")
    print(f"{'target Mb/s':>12}{'x fastest':>10}{'packets/s':>11}{'MB/s':>8}{'lost':>7}"
          f"{'CPU ms/MB':>11}")
    for k in RATE_MULTIPLES:
        s = sustained(rate * k, seconds, frame_bytes)
        print(f"{s.rate_target_mbps:>12.1f}{k:>10g}{s.pps:>11.0f}{s.mb_s:>8.2f}{s.lost:>7d}"
              f"{s.cpu_s_per_mb * 1e3:>11.2f}")


def register(app: typer.Typer) -> None:
    """Add ``radar`` to the ``bench`` group."""
    bench_group(app).command("radar")(radar_command)

"""``batmobility calibrate``: range bias and channel phases from a corner-reflector capture."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer


def calibrate(
    capture: Annotated[str, typer.Argument(
        help="capture folder or ROS bag of a corner reflector at boresight (docs/radar-io.md)")],
    reflector_range: Annotated[float, typer.Option(
        "--reflector-range", help="true distance radar -> reflector, m")],
    search_window: Annotated[float, typer.Option(
        help="width of the range window searched around --reflector-range, m")] = 0.2,
    profile: Annotated[str | None, typer.Option(
        help="profile name or .toml to write the calibration into (with --out-profile)")] = None,
    out_profile: Annotated[Path | None, typer.Option(
        help="profile TOML to write: --profile with this calibration for the capture's role")
    ] = None,
) -> None:
    """Estimate compRangeBiasAndRxChanPhase offline (TI's measureRangeBiasAndRxChanPhase
    procedure) and print the cfg line; optionally write it into a profile."""
    import tomli_w

    from onboard_agent.errors import UserError
    from onboard_agent.radar.calibration import measure
    from onboard_agent.radar.profile import load_profile, profile_from_dict
    from onboard_agent.runtime.replay import open_recording

    if (profile is None) != (out_profile is None):
        raise UserError("--profile and --out-profile go together (the profile to start from "
                        "and the file to write)")
    with open_recording(capture) as src:
        cal = measure(src.raw_frames(), src.radar, reflector_range, search_window)
        radar, role = src.radar, src.role
    typer.echo(f"reflector at {cal.measured_range_m:.4f} m (true {reflector_range:g} m), "
               f"range bias {cal.range_bias_m:+.4f} m, SNR {cal.snr_db:.1f} dB, "
               f"{cal.frames} frames")
    typer.echo(cal.cfg_line())
    if profile is not None and out_profile is not None:
        prof = load_profile(profile)
        data = prof.to_toml_dict()
        data[role].update(range_bias_m=cal.range_bias_m, rx_phase_comp=list(cal.rx_phase_comp))
        checked = profile_from_dict(data, str(out_profile))
        try:
            out_profile.write_text(tomli_w.dumps(checked.to_toml_dict()))
        except OSError as exc:
            raise UserError(f"--out-profile {out_profile}: cannot write: "
                            f"{exc.strerror or exc}") from None
        typer.echo(f"wrote {out_profile}: profile {prof.name} with the {role} radar "
                   f"({radar.board}) calibrated")


def register(app: typer.Typer) -> None:
    app.command("calibrate")(calibrate)

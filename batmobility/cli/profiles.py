"""``batmobility profiles`` (table, check) and ``batmobility cfg`` (print a TI .cfg)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from onboard_agent.errors import ConfigError
from onboard_agent.radar.cfg import cfg_text, parse_cfg, radar_config_from_cfg
from onboard_agent.radar.profile import Profile, available_profiles, load_profile

profiles_app = typer.Typer(
    help=(
        "The update-rate profiles (paper Table 1 + chirp designs).\n\n"
        "Without a subcommand: a table of every shipped profile and its derived quantities."
    ),
    invoke_without_command=True,
    no_args_is_help=False,
)

ROWS: list[tuple[str, str]] = [
    ("update rate (Hz)", "p.update_rate_hz"),
    ("T_int (ms), realised", "f'{p.flow.integration_time_ms:g}, {p.realised_integration_ms:.1f}'"),
    ("theta res / max (deg)", "f'{p.flow.theta_res_deg:g} / {p.flow.theta_max_deg:g}'"),
    ("K (range subsample)", "p.flow.range_subsample"),
    ("heatmap M x N", "f'{p.flow.heatmap_rows} x {p.flow.heatmap_cols}'"),
    ("model", "p.model"),
    ("FIFO loops", "p.fifo_loops"),
    ("down: chirp / loop (us)", "f'{p.down.chirp_period_us:g} / {p.down.loop_time_us:g}'"),
    ("down: loops per frame", "p.down.loops_per_frame"),
    ("down: bandwidth (GHz)", "f'{p.down.bandwidth_ghz:.2f}'"),
    ("down: range res (m)", "f'{p.down.range_resolution_m:.4f}'"),
    ("down: max / usable range (m)", "f'{p.down.max_range_m:.2f} / {p.down.usable_range_m:.2f}'"),
    ("down: v_max (m/s, TDM)", "f'{p.down.v_max_m_s:.3f}'"),
    ("down: v_res frame / FIFO (m/s)", "f'{p.down.v_res_m_s:.3f} / {p.fifo_v_res_m_s:.4f}'"),
    ("down: duty cycle", "f'{p.down.duty_cycle:.1%}'"),
    ("down: data rate (Mb/s)", "f'{p.down.data_rate_mbps:.1f}'"),
    ("front: loops per frame", "p.front.loops_per_frame"),
    ("front: range res (m)", "f'{p.front.range_resolution_m:.4f}'"),
    ("front: max range (m)", "f'{p.front.max_range_m:.2f}'"),
    ("front: v_max (m/s, TDM)", "f'{p.front.v_max_m_s:.2f}'"),
    ("front: duty cycle", "f'{p.front.duty_cycle:.1%}'"),
    ("front: data rate (Mb/s)", "f'{p.front.data_rate_mbps:.1f}'"),
]


def profile_table(profiles: list[Profile]) -> str:
    """A plain-text table, one column per profile."""
    cells = [[str(eval(expr, {}, {"p": p})) for p in profiles] for _, expr in ROWS]
    head = ["", *[p.name for p in profiles]]
    rows = [head, *[[label, *vals] for (label, _), vals in zip(ROWS, cells, strict=True)]]
    widths = [max(len(r[i]) for r in rows) for i in range(len(head))]
    lines = []
    for i, r in enumerate(rows):
        lines.append("  ".join(c.ljust(w) if j == 0 else c.rjust(w)
                               for j, (c, w) in enumerate(zip(r, widths, strict=True))))
        if i == 0:
            lines.append("-" * len(lines[0]))
    return "\n".join(lines)


@profiles_app.callback()
def profiles_table(ctx: typer.Context) -> None:
    """Print every profile with its derived quantities."""
    if ctx.invoked_subcommand is None:
        typer.echo(profile_table([load_profile(n) for n in available_profiles()]))


@profiles_app.command("check")
def profiles_check(
    file: Annotated[Path, typer.Argument(help="a profile .toml or a TI .cfg file")],
    board: Annotated[
        str | None, typer.Option(help="board of a .cfg (default: from its header/band)")
    ] = None,
) -> None:
    """Validate a profile TOML or a TI .cfg against the board limits.

    Prints every problem with the field, value and limit and exits 2; prints the derived
    quantities and exits 0 when the file is valid.
    """
    if file.suffix == ".cfg":
        try:
            text = file.read_text()
        except OSError as exc:
            raise ConfigError(f"cannot read: {exc.strerror}", str(file)) from None
        cfg = parse_cfg(text, str(file))
        for w in cfg.warnings:
            typer.echo(f"warning: {file}: {w}", err=True)
        radar = radar_config_from_cfg(cfg, board)
        problems = radar.problems()
        if problems:
            raise ConfigError(problems, str(file))
        typer.echo(f"{file}: valid for {radar.board}")
        for k, v in radar.derived().items():
            typer.echo(f"  {k:22s} {v:.6g}")
        return
    prof = load_profile(file)
    typer.echo(f"{file}: valid profile {prof.name}")
    typer.echo(profile_table([prof]))


@profiles_app.command("from-cfg")
def profiles_from_cfg(
    file: Annotated[Path, typer.Argument(help="a TI .cfg (downward or forward radar)")],
    name: Annotated[str | None, typer.Option(help="profile name (default: the file's stem)")
                    ] = None,
    board: Annotated[
        str | None, typer.Option(help="board of the .cfg (default: from its header/band)")
    ] = None,
    out: Annotated[Path | None, typer.Option(help="write the profile TOML here")] = None,
) -> None:
    """Make a profile from a cfg (chirp, frame, calibration) and say which shipped model
    serves it, on that model's physical grid (docs/profiles.md); a 12-channel cfg is the
    downward radar, an 8-channel one the forward radar."""
    import tomli_w

    from onboard_agent.radar.fromcfg import (
        profile_for_cfg,
        profile_for_front_cfg,
        window_samples,
    )

    try:
        text = file.read_text()
    except OSError as exc:
        raise ConfigError(f"cannot read: {exc.strerror}", str(file)) from None
    radar = radar_config_from_cfg(parse_cfg(text, str(file)), board)
    problems = radar.problems()
    if problems:
        raise ConfigError(problems, str(file))
    if radar.num_virtual == 12:
        prof = profile_for_cfg(radar, name or file.stem)
        _describe_down(file, prof)
    else:
        prof = profile_for_front_cfg(radar, name or file.stem)
        f, rows = prof.front, prof.obstacle.range_rows
        assert rows is not None
        typer.echo(f"{file}: profile {prof.name}, forward radar served by the "
                   f"{prof.model_profile} collision grid ({rows[2]} range rows of "
                   f"{rows[1]:.4f} m, {prof.obstacle.num_angles} angles)")
        typer.echo(f"  range resolution {f.range_resolution_m:.4f} m: the range DFT uses the "
                   f"first {window_samples(f, rows[1])} of {f.samples} samples (the serving "
                   f"bandwidth); ln-power offset {prof.obstacle.log_power_offset:+.3f}")
        typer.echo(f"  {f.loops_per_frame} loops = Capon snapshots per {f.frame_period_ms:g} ms "
                   f"frame; the downward radar is {prof.model_profile}'s, re-framed")
    if out is not None:
        try:
            out.write_text(tomli_w.dumps(prof.to_toml_dict()))
        except OSError as exc:
            raise ConfigError(f"cannot write: {exc.strerror}", str(out)) from None
        typer.echo(f"wrote {out}")


def _describe_down(file: Path, prof: Profile) -> None:
    d = prof.down
    span = prof.flow.doppler_span_m_s
    assert span is not None
    typer.echo(f"{file}: profile {prof.name}, served by the {prof.model_profile} flow model "
               f"({prof.model}, {prof.flow.heatmap_rows} x {prof.flow.heatmap_cols})")
    typer.echo(f"  frame {d.frame_period_ms:g} ms ({prof.update_rate_hz:.2f} Hz), "
               f"{d.loops_per_frame} loops of {d.loop_time_us:g} us; FIFO {prof.fifo_loops} "
               f"loops = {prof.realised_integration_ms:.1f} ms")
    typer.echo(f"  doppler: v_max {d.v_max_m_s:.3f} m/s, FIFO resolution "
               f"{prof.fifo_v_res_m_s:.4f} m/s, resampled onto the model's rows "
               f"{span[0]:.3f}..{span[1]:.3f} m/s")
    if d.v_max_m_s < span[1]:
        typer.echo(f"  note: radial speeds above {d.v_max_m_s:.2f} m/s alias (the model's rows "
                   f"beyond read empty)")
    typer.echo(f"  range resolution {d.range_resolution_m:.4f} m, usable range "
               f"{d.usable_range_m:.2f} m (altitude limit); range bias "
               f"{d.range_bias_m:g} m from compRangeBiasAndRxChanPhase")


def cfg_command(
    profile: Annotated[str, typer.Argument(help="profile name (15hz, 30hz, 40hz, 50hz) or .toml")],
    radar: Annotated[str, typer.Option(help="down (xWR6843ISK-ODS) or front (IWR1843BOOST)")] = (
        "down"
    ),
    out: Annotated[Path | None, typer.Option(help="write to this file instead of stdout")] = None,
) -> None:
    """Print the complete TI mmWave SDK CLI configuration (.cfg) of a profile's radar."""
    text = cfg_text(load_profile(profile).radar(radar))
    if out is None:
        typer.echo(text, nl=False)
    else:
        out.write_text(text)
        typer.echo(f"wrote {out}")


def register(app: typer.Typer) -> None:
    app.add_typer(profiles_app, name="profiles")
    app.command("cfg")(cfg_command)

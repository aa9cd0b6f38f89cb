"""A profile for any downward cfg, served by a shipped flow model on its physical grid.

A flow model was trained on heatmaps whose axes are physical: rows are radial velocity
intervals (m/s), columns angles (sin theta of the same array), integrated over T_int seconds.
A cfg with other chirps (another v_max, loop time, frame period) gives other doppler bins; the
profile made here keeps the serving profile's T_int (s), angle grid, K and M x N and sets
``flow.doppler_span_m_s`` to the serving model's velocity span, so that
:func:`onboard_agent.dsp.flow.doppler_row_weights` resamples the cfg's bins onto the model's
rows (velocities beyond the cfg's v_max read as the bottom of the ln-power window).

Levels: the ln-power window moves with the per-bin power of a doppler-spread (floor) return,
``N_d lambda / T_loop`` (the DFT's gain ``N_d`` times the PSD's velocity-to-frequency factor
``lambda / (2 T_loop)``), so a floor seen through the cfg lands where the model expects it.

A cfg is refused (one line naming the nearest profile and the parameter) when the board or
the chirp TX order is not the model's (the sub-arrays of ARCHITECTURE 4.1 need TX0, TX1, TX2),
when one frame lasts longer than T_int, or when the FIFO's doppler resolution is coarser than
the model's rows.
"""

from __future__ import annotations

import math

from onboard_agent.errors import ConfigError
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.profile import Profile, available_profiles, load_profile, profile_from_dict


def doppler_level(profile: Profile) -> float:
    """ln of the per-bin power factor ``N_d lambda / T_loop`` of a doppler-spread return."""
    d = profile.down
    return math.log(profile.fifo_loops * d.wavelength_m / (d.loop_time_us * 1e-6))


def nearest_profiles(radar: RadarConfig) -> list[Profile]:
    """Shipped profiles, nearest update rate to the cfg's frame rate first."""
    rate = radar.frame_rate_hz
    shipped = [load_profile(n) for n in available_profiles()]
    return sorted(shipped, key=lambda p: (abs(p.update_rate_hz - rate), p.update_rate_hz))


def why_not(ref: Profile, radar: RadarConfig) -> str | None:
    """The parameter that keeps ``ref``'s model from serving ``radar`` (None: it can)."""
    want = ref.down
    board = want.board_spec
    if radar.board != want.board:
        return f"board {radar.board}: the flow models are for {want.board}"
    if radar.num_virtual != 12 or radar.tx_order != board.tx_order:
        return (f"chirpCfg TX order {radar.tx_order} / channelCfg rxChannelEn {radar.rx_mask}: "
                f"the sub-arrays need TX order {board.tx_order} and all 4 RX (12 channels)")
    t_int = ref.flow.integration_time_ms
    if radar.frame_period_ms > t_int:
        return (f"frameCfg framePeriodicity {radar.frame_period_ms:g} ms exceeds T_int "
                f"{t_int:g} ms of profile {ref.name}")
    edges = ref.doppler_row_edges_m_s()
    row = float(edges[1] - edges[0])
    trial = _served(ref, radar, ref.name + "-trial", check=False)
    if trial.fifo_v_res_m_s > row:
        return (f"doppler resolution {trial.fifo_v_res_m_s:.3f} m/s over T_int {t_int:g} ms is "
                f"coarser than the {row:.3f} m/s rows of profile {ref.name}'s model")
    if trial.fifo_loops < ref.flow.heatmap_rows:
        return (f"frameCfg numLoops {radar.loops_per_frame}: {trial.fifo_loops} loops in T_int "
                f"give fewer doppler bins than the {ref.flow.heatmap_rows} rows of {ref.name}")
    return None


def _served(ref: Profile, radar: RadarConfig, name: str, check: bool = True) -> Profile:
    data = ref.to_toml_dict()
    edges = ref.doppler_row_edges_m_s()
    data.update(name=name, update_rate_hz=radar.frame_rate_hz,
                model_profile=ref.model_profile or ref.name,
                description=f"cfg served by the {ref.name} flow model on its physical grid")
    data["flow"]["doppler_span_m_s"] = [float(edges[0]), float(edges[-1])]
    # the cfg's own usable range bounds the altitude (no required_range_m)
    data["down"] = radar.model_dump(mode="json", exclude_none=True,
                                    exclude={"required_range_m"})
    prof = Profile.model_validate(data)
    shift = doppler_level(prof) - doppler_level(ref)
    lo, hi = ref.flow.log_power_range
    data["flow"]["log_power_range"] = [lo + shift, hi + shift]
    if not check:
        return Profile.model_validate(data)
    return profile_from_dict(data, f"profile {name} (from cfg)")


def profile_for_cfg(radar: RadarConfig, name: str) -> Profile:
    """A validated profile running ``radar`` (a downward cfg) with the nearest shipped model
    that can serve it; :class:`ConfigError` naming the nearest profile and the parameter."""
    ranked = nearest_profiles(radar)
    reasons = [(ref, why_not(ref, radar)) for ref in ranked]
    for ref, reason in reasons:
        if reason is None:
            return _served(ref, radar, name)
    nearest, reason = reasons[0]
    raise ConfigError(f"no shipped flow model can serve this cfg; nearest profile "
                      f"{nearest.name}: {reason}")

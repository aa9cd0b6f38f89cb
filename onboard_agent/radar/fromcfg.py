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
the chirp TX order is not the model's (the sub-arrays of architecture.md 4.1 need TX0, TX1, TX2),
when one frame lasts longer than T_int, or when the FIFO's doppler resolution is coarser than
the model's rows.

Forward cfgs (:func:`profile_for_front_cfg`): the collision model reads Capon crops on a
fixed range grid, so the served profile sets ``obstacle.range_rows`` to the serving profile's
rows; the range DFT is then evaluated at those ranges over the first ``N_w`` samples, the part
of the cfg's sweep with the serving grid's bandwidth (:func:`onboard_agent.dsp.capon.range_dft`),
so each row has the serving chirp's range resolution. ``obstacle.log_power_offset`` is
``2 ln(sum w_ref / sum w_Nw)``: the Hann window's coherent gain (a surface's power per bin
grows with its square). The downward radar of such a profile is the serving profile's,
re-framed at the cfg's frame rate and served like a downward cfg.
"""

from __future__ import annotations

import math

import numpy as np

from onboard_agent.errors import ConfigError
from onboard_agent.radar.chirp import C, RadarConfig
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


def window_samples(front: RadarConfig, step_m: float) -> int:
    """Samples of ``front``'s sweep with range resolution ``step_m``: ``c f_s / (2 S step)``."""
    n = round(C * front.sample_rate_ksps * 1e3 / (2.0 * front.slope_mhz_us * 1e12 * step_m))
    return max(2, min(front.samples, n))


def why_not_front(ref: Profile, radar: RadarConfig) -> str | None:
    """The parameter that keeps ``ref``'s collision grid from serving the forward ``radar``."""
    want = ref.front
    if radar.board != want.board:
        return f"board {radar.board}: the collision model is for {want.board}"
    if radar.tx_order != want.tx_order or radar.num_virtual != 8:
        return (f"chirpCfg TX order {radar.tx_order} / channelCfg rxChannelEn {radar.rx_mask}: "
                f"the 8-element azimuth array needs TX order {want.tx_order} and all 4 RX")
    if radar.loops_per_frame < 8:
        return (f"frameCfg numLoops {radar.loops_per_frame}: fewer Capon snapshots than the 8 "
                "channels")
    step = want.range_resolution_m
    if radar.range_resolution_m > step * (1 + 1e-9):
        return (f"range resolution {radar.range_resolution_m:.4f} m is coarser than the "
                f"{step:.4f} m rows of profile {ref.name}'s collision model")
    far = ref.obstacle.max_range_m + step / 2
    if radar.usable_range_m < far:
        return (f"usable range {radar.usable_range_m:.2f} m does not reach the {far:.2f} m the "
                f"collision model's rows span")
    down = _reframed_down(ref, radar.frame_period_ms)
    if down is None:
        return (f"frameCfg framePeriodicity {radar.frame_period_ms:g} ms: the downward radar of "
                f"profile {ref.name} does not fit in it")
    return why_not(ref, down)


def _reframed_down(ref: Profile, frame_period_ms: float) -> RadarConfig | None:
    """``ref``'s downward chirp at another frame period (loops back to back), or None."""
    data = ref.to_toml_dict()
    data["update_rate_hz"] = 1000.0 / frame_period_ms
    data["down"].pop("loops_per_frame", None)
    data["front"]["loops_per_frame"] = 1  # the front radar is replaced; any valid value
    try:
        down = Profile.model_validate(data).down
    except ValueError:
        return None
    return None if down.problems() else down


def profile_for_front_cfg(radar: RadarConfig, name: str) -> Profile:
    """A validated profile running the forward ``radar`` with the nearest shipped collision
    grid that can serve it; :class:`ConfigError` naming the nearest profile and parameter."""
    ranked = nearest_profiles(radar)
    reasons = [(ref, why_not_front(ref, radar)) for ref in ranked]
    for ref, reason in reasons:
        if reason is None:
            down = _reframed_down(ref, radar.frame_period_ms)
            assert down is not None
            data = _served(ref, down, name).to_toml_dict()
            data["front"] = radar.model_dump(mode="json", exclude_none=True,
                                             exclude={"required_range_m"})
            rows = ref.front_rows_m()
            data["obstacle"]["range_rows"] = [float(rows[0]), ref.front.range_resolution_m,
                                              int(rows.size)]
            n_win = window_samples(radar, ref.front.range_resolution_m)
            data["obstacle"]["log_power_offset"] = 2.0 * math.log(
                float(np.hanning(ref.front.samples).sum()) / float(np.hanning(n_win).sum()))
            data["description"] = (f"forward cfg served by the {ref.name} collision grid; "
                                   f"downward radar of {ref.name} re-framed")
            return profile_from_dict(data, f"profile {name} (from cfg)")
    nearest, reason = reasons[0]
    raise ConfigError(f"the collision model cannot serve this cfg; nearest profile "
                      f"{nearest.name}: {reason}")

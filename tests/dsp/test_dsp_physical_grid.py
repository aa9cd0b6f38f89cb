"""Heatmaps on a model's physical grid: a cfg with other chirps (the authors' lab cfg,
v_max 0.80 m/s, 1.5 ms loops) resampled onto the rows of the 30hz model (m/s); a forward cfg
with finer range bins resampled onto the collision model's range rows (m)."""

from __future__ import annotations

import math
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from dsp_synth import at_angle, frame_cube, frames, radial_velocity
from helpers import profile

from onboard_agent.dsp import CaponProcessor, FlowProcessor
from onboard_agent.dsp.flow import doppler_row_weights
from onboard_agent.dsp.flow_quality import HeatmapAxes
from onboard_agent.dsp.reference import ReferenceFlow, reference_range_angle
from onboard_agent.dsp.resize import area_weights
from onboard_agent.radar.cfg import parse_cfg, radar_config_from_cfg
from onboard_agent.radar.fromcfg import profile_for_cfg, profile_for_front_cfg
from onboard_agent.radar.profile import Profile

LAB_CFG = Path(__file__).parents[1] / "radar" / "data" / "6843ods_doppler_v0.cfg"


@cache
def lab() -> Profile:
    return profile_for_cfg(radar_config_from_cfg(parse_cfg(LAB_CFG.read_text())), "lab")


def fill_count(p: Profile) -> int:
    return math.ceil(p.fifo_loops / p.down.loops_per_frame)


def test_own_span_reproduces_the_area_resize() -> None:
    p = profile("30hz")
    edges = p.doppler_row_edges_m_s()
    same = p.model_copy(update={"flow": p.flow.model_copy(
        update={"doppler_span_m_s": (float(edges[0]), float(edges[-1]))})})
    np.testing.assert_allclose(doppler_row_weights(same), area_weights(p.fifo_loops, 24),
                               atol=1e-12)


def test_lab_profile_rows_are_the_30hz_models_rows() -> None:
    p, ref = lab(), profile("30hz")
    assert p.model_profile == "30hz" and p.model_path.name == "flow_30hz.onnx"
    assert p.fifo_loops == 61  # T_int 100 ms at 20 loops per 33 ms frame
    np.testing.assert_allclose(HeatmapAxes.from_profile(p).v_r_m_s,
                               HeatmapAxes.from_profile(ref).v_r_m_s, atol=1e-12)
    w = doppler_row_weights(p)
    covered = w.sum(axis=1)
    v = HeatmapAxes.from_profile(p).v_r_m_s
    v_max = p.fifo_loops // 2 * p.fifo_v_res_m_s
    assert np.all(covered[np.abs(v) < v_max - 0.14] > 0.999)  # inside +-v_max: all of it
    assert np.all(covered[np.abs(v) > v_max + 0.14] == 0.0)  # beyond: nothing


@pytest.mark.parametrize("v_r", [0.45, -0.3, 0.7])
def test_a_mover_lands_in_the_row_of_its_velocity(v_r: float) -> None:
    """The same radial velocity peaks in the same row for the lab cfg as for the 30hz
    profile's own chirps: the rows are m/s, not bin numbers."""
    rows = []
    for p in (lab(), profile("30hz")):
        proc = FlowProcessor(p)
        target = radial_velocity(at_angle(1.2, 0.0, amplitude=20.0), v_r)
        res = None
        for cube in frames(p.down, [target], fill_count(p), noise_std=2.0):
            res = proc.update(cube)
        assert res is not None and res.valid and res.heatmap is not None
        row = int(np.unravel_index(np.argmax(res.heatmap[0]), res.heatmap[0].shape)[0])
        edges = p.doppler_row_edges_m_s()
        assert edges[row] - 0.03 <= v_r <= edges[row + 1] + 0.03, (p.name, row, edges[row])
        rows.append(row)
    assert rows[0] == rows[1]


def test_fast_equals_reference_on_the_physical_grid() -> None:
    p = lab()
    rng = np.random.default_rng(3)
    scat = [radial_velocity(at_angle(1.0, 20.0, amplitude=30.0), 0.3),
            radial_velocity(at_angle(2.1, -35.0, "y", amplitude=15.0), -0.6),
            at_angle(0.05, 0.0, amplitude=400.0)]
    fast, ref = FlowProcessor(p), ReferenceFlow(p)
    checked = 0
    for f in range(fill_count(p) + 2):
        cube = frame_cube(p.down, scat, f, noise_std=5.0, rng=rng)
        a, b = fast.update(cube), ref.update(cube)
        assert a.valid == b.valid
        if a.valid:
            assert a.heatmap is not None and b.heatmap is not None
            np.testing.assert_allclose(a.heatmap, b.heatmap, atol=2e-4)
            checked += 1
    assert checked == 3


FRONT_CFG = Path(__file__).parents[1] / "radar" / "data" / "1843_doppler_v0.cfg"


@cache
def front_lab() -> Profile:
    """xwr_raw_ros's 1843_doppler_v0.cfg (4.68 cm bins, 20 loops) on the 30hz Capon grid."""
    return profile_for_front_cfg(radar_config_from_cfg(parse_cfg(FRONT_CFG.read_text())), "f")


@pytest.mark.parametrize("r_m", [0.62, 1.05, 2.3])
def test_a_reflector_lands_in_the_range_row_of_its_distance(r_m: float) -> None:
    rows = []
    for p in (front_lab(), profile("30hz")):
        proc = CaponProcessor(p)
        res = proc.update(frame_cube(p.front, [at_angle(r_m, 12.0, amplitude=50.0)], 0,
                                     noise_std=2.0))
        assert res.valid and res.power is not None and res.power.shape == (39, 91)
        r, a = np.unravel_index(np.argmax(res.power), res.power.shape)
        assert abs(res.ranges_m[r] - r_m) <= 0.04 and abs(res.angles_deg[a] - 12.0) <= 1.0
        rows.append((int(r), float(res.power[r, a])))
    assert rows[0][0] == rows[1][0]
    assert abs(rows[0][1] - rows[1][1]) < 0.3  # log_power_offset: the same level (ln; 0.12)


def test_front_fast_equals_reference_on_the_served_grid() -> None:
    p = front_lab()
    rng = np.random.default_rng(7)
    scat = [radial_velocity(at_angle(1.3, -20.0, amplitude=40.0), 0.5),
            at_angle(0.02, 0.0, amplitude=500.0)]
    proc = CaponProcessor(p)
    for f in range(2):
        cube = frame_cube(p.front, scat, f, noise_std=4.0, rng=rng)
        a, b = proc.update(cube), reference_range_angle(cube, p)
        assert a.valid and b.valid and a.power is not None and b.power is not None
        np.testing.assert_allclose(a.power, b.power, atol=2e-3)
        np.testing.assert_array_equal(a.ranges_m, b.ranges_m)

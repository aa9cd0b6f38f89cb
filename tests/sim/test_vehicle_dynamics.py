"""The simulated PX4's airframe against PX4 SIH's (src/modules/simulation/simulator_sih).

SIH's multicopter works against a linear drag, -SIH_KDV x velocity (SIH_KDV 1.0 N/(m/s),
SIH_MASS 1.0 kg): to cruise it leans its thrust by atan(drag x v / g), and that lean is
what the radar in the loop sees as attitude. The simulated PX4 had no drag: it cruised
level. Deterministic: the physics step is called directly (no thread, no clock).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from functools import partial

import numpy as np
import pytest

from onboard_agent.flight import px4
from onboard_agent.sim.px4.hil_truth import (
    SIH_DRAG_PER_S,
    SIH_HEADING_ALIGN_SD_DEG,
    SIH_HEADING_CONVERGE_RAD,
    SIH_TILT_JITTER_MRAD,
    SIH_TILT_JITTER_TAU_S,
)
from onboard_agent.sim.px4.land import G
from onboard_agent.sim.px4.vehicle import SimVehicle, SimVehicleConfig

DT = 0.005


def _cruise(v_north: float, seconds: float, drag: float, jitter_mrad: float = 0.0,
            seed: int = 0, on_step: Callable[[SimVehicle], None] | None = None) -> SimVehicle:
    """A vehicle in the air at 1 m, OFFBOARD with a north velocity setpoint, flown for
    ``seconds`` on an ideal IMU (no noise, no bias, so the estimate is the truth)."""
    cfg = SimVehicleConfig(listen_port=0, accel_bias_xy=(0.0, 0.0), accel_noise_m_s2=0.0,
                           gyro_noise_rad_s=0.0, baro_walk_m_per_sqrt_s=0.0, drag_per_s=drag,
                           tilt_jitter_mrad=jitter_mrad, tilt_jitter_tau_s=SIH_TILT_JITTER_TAU_S,
                           seed=seed)
    v = SimVehicle(cfg)
    v.armed, v.mode, v._took_off, v._ramp = True, px4.OFFBOARD, True, 1.0
    v.p, v.on_floor = [0.0, 0.0, -1.0], False
    v.est.pd = -1.0 + cfg.baro_offset_m
    v._sp = (v_north, 0.0, 0.0, 0.0)
    for _ in range(int(seconds / DT)):
        v._t += DT
        v._step(DT)
        if on_step is not None:
            on_step(v)
    return v


def test_cruise_leans_against_sihs_drag() -> None:
    s = _cruise(0.4, 20.0, SIH_DRAG_PER_S).truth()
    assert s.velocity[0] == pytest.approx(0.4, abs=0.01)  # PX4's velocity PID (I term) holds it
    assert s.pitch == pytest.approx(-math.atan(SIH_DRAG_PER_S * 0.4 / G), abs=math.radians(0.2))



def test_the_attitude_wanders_as_sihs_does_and_the_velocity_loop_holds() -> None:
    """SIH hovering on the radar flow leans 1.5-2.1 mrad rms per axis about what it is asked
    (its ulogs); the built-in vehicle leaned 0.4-0.5 mrad. With the jitter the true lean and
    the acceleration the IMU feels carry it, the mean velocity stays on the setpoint, and the
    same seed flies the same wander."""
    rows: list[tuple[float, float, float, float]] = []

    def keep(v: SimVehicle) -> None:
        s = v.truth()
        rows.append((s.roll, s.pitch, v.a[0], v.v[0]))

    _cruise(0.0, 30.0, SIH_DRAG_PER_S, SIH_TILT_JITTER_MRAD, seed=3, on_step=keep)
    a = np.asarray(rows[int(5.0 / DT):])
    for axis in (0, 1):  # roll, pitch in mrad
        assert 1.2 < float(np.std(a[:, axis])) * 1e3 < 1.9
    assert float(np.std(a[:, 2])) > 0.01  # m/s^2: the IMU feels the wander
    assert abs(float(np.mean(a[:, 3]))) < 0.003  # m/s: the hold is not pushed anywhere
    first, second = (_cruise(0.0, 2.0, SIH_DRAG_PER_S, SIH_TILT_JITTER_MRAD, seed=3).truth()
                     for _ in range(2))
    assert (first.position, first.velocity, first.roll) == (second.position, second.velocity,
                                                            second.roll)
    calm = []
    _cruise(0.0, 30.0, SIH_DRAG_PER_S, on_step=lambda v: calm.append(v.truth().roll))
    assert float(np.std(calm[int(5.0 / DT):])) < 1e-4  # no jitter asked: a level hover


def test_ekf2s_heading_alignment_error_decays_as_the_vehicle_turns() -> None:
    """SIH's EKF2 took off 0.4-3.7 deg off in heading with EKF2_MAG_DECL right, and came to
    within 0.2-0.8 deg after 160-200 deg of turns (its ulogs): one draw per boot and seed,
    kept while the vehicle does not turn, an e-fold per SIH_HEADING_CONVERGE_RAD of turning."""
    def boot(seed: int) -> SimVehicle:
        return SimVehicle(SimVehicleConfig(listen_port=0, seed=seed,
                                           heading_align_sd_deg=SIH_HEADING_ALIGN_SD_DEG,
                                           heading_converge_rad=SIH_HEADING_CONVERGE_RAD))

    draws = [boot(seed).heading_offset for seed in range(40)]
    assert boot(7).heading_offset == draws[7]  # the seed's
    assert math.degrees(float(np.std(draws))) == pytest.approx(SIH_HEADING_ALIGN_SD_DEG, rel=0.35)
    v = boot(7)
    start = v.heading_offset
    assert v.yaw_error == pytest.approx(start)  # EKF2_MAG_DECL 0 at a 0 deg site: the draw alone
    v.armed, v.mode, v._took_off, v._ramp = True, px4.OFFBOARD, True, 1.0
    v.p, v.on_floor = [0.0, 0.0, -1.0], False
    v.est.pd = -1.0 + v.config.baro_offset_m
    v._sp = (0.0, 0.0, 0.0, 0.0)
    for _ in range(int(2.0 / DT)):  # hovering without turning: kept
        v._t += DT
        v._step(DT)
    assert v.heading_offset == pytest.approx(start)
    v._sp = (0.0, 0.0, 0.0, 1.0)  # 1 rad/s of yaw for 2 pi rad
    turned = 0.0
    while turned < 2 * math.pi:
        v._t += DT
        v._step(DT)
        turned += abs(v.yaw_rate) * DT
    assert v.heading_offset == pytest.approx(start * math.exp(-turned / SIH_HEADING_CONVERGE_RAD),
                                             rel=0.05)


def test_ekf2s_tilt_error_is_flown_and_the_velocity_integrator_takes_it_up() -> None:
    """PX4 levels the attitude EKF2 estimates. An accelerometer bias b makes EKF2 level
    itself off by -b / g on the ground, so in the air the vehicle accelerates by b (EKF2's
    velocity sees that: the IMU's reading through the wrong attitude cancels the bias) until
    the velocity loop's integrator holds -b; then it hovers truly level. SITL after take-off:
    a ~2 mrad tilt error against ~18 mm/s^2 of bias estimate. The built-in vehicle used to
    fly the true attitude: no push, integrator at 0."""
    bias = 0.05
    v = SimVehicle(SimVehicleConfig(listen_port=0, accel_bias_xy=(bias, 0.0),
                                    accel_noise_m_s2=0.0, gyro_noise_rad_s=0.0,
                                    baro_walk_m_per_sqrt_s=0.0, drag_per_s=SIH_DRAG_PER_S))
    assert v.est.axes[0].tilt_err == pytest.approx(-bias / G)
    v.armed, v.mode, v._took_off, v._ramp = True, px4.OFFBOARD, True, 1.0
    v.p, v.on_floor = [0.0, 0.0, -1.0], False
    v.est.pd = -1.0 + v.config.baro_offset_m
    v._sp = (0.0, 0.0, 0.0, 0.0)
    peak = 0.0
    for _ in range(int(30.0 / DT)):
        v._t += DT
        v._step(DT)
        peak = max(peak, v.v[0])
    assert peak > 0.01  # m/s: pushed north by the bias before the integrator caught it
    assert v.p[0] > 0.01  # and carried off by it (no flow here to bring it back)
    assert v._v_int[0] == pytest.approx(-bias, abs=0.005)
    assert abs(v.v[0]) < 0.003
    assert abs(v.truth().pitch) < 2e-4  # level in truth, EKF2 believing -b / g


def _record_north_speed(out: list[float], v: SimVehicle) -> None:
    out.append(v.truth().velocity[0])


def test_the_profile_evaluations_fast_step_is_faster_than_15_hz_can_read() -> None:
    """The fast cruise of ``evaluate flight --segment-seeds`` must pass the 15 / 30 Hz v_max
    in truth, not only as a command. Against SIH's drag PX4's velocity loop holds 64 % of a
    step until its integrator catches up: 1.75 m/s for 2.2 s never passes 1.62 m/s (it did
    not in the 2026-12-25 evaluation, whose fast cruise peaked at 1.2 m/s); with the
    evaluation vehicle's rotor drag it does, and stays below the 40 / 50 Hz v_max."""
    from batmobility.evaluate_profiles import EVAL_DRAG_PER_S, FAST_M_S, FAST_S
    from onboard_agent.radar.profile import load_profile

    slow, fast = (load_profile(p).down.v_max_m_s for p in ("15hz", "50hz"))
    for drag, faster in ((EVAL_DRAG_PER_S, True), (SIH_DRAG_PER_S, False)):
        speeds: list[float] = []
        _cruise(FAST_M_S, FAST_S, drag, on_step=partial(_record_north_speed, speeds))
        above = sum(s > slow for s in speeds) * DT
        assert (above > 0.5) == faster, (drag, max(speeds), above)
        assert max(speeds) < fast


def test_measurements_are_fused_with_the_attitude_of_their_time() -> None:
    """EKF2 fuses a range at arrival - EKF2_RNG_DELAY against the state then, its tilt
    correction included. Regression (2026-12-25): the simulated EKF2 used the attitude at
    arrival, so a range held back longer (the agent's hold, flight/params.py) read a later
    tilt, and in a fast step's acceleration the 40 Hz flight changed with the range delay."""
    pitches: list[tuple[float, float]] = []
    v = _cruise(1.75, 0.2, SIH_DRAG_PER_S,
                on_step=lambda veh: pitches.append((veh.truth().t, veh.truth().pitch)))
    delay = 0.038
    t_then, pitch_then = next((t, p) for t, p in reversed(pitches) if t <= pitches[-1][0] - delay)
    then = v._attitude_at(pitches[-1][0] - delay)
    assert then.pitch == pytest.approx(pitch_then) and abs(pitch_then - pitches[-1][1]) > 0.01
    assert v._attitude_at(pitches[-1][0]).pitch == pytest.approx(pitches[-1][1])
    assert t_then > pitches[0][0]

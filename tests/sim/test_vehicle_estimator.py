"""The simulated PX4's horizontal velocity estimate responds to flow as EKF2 does.

PX4 SITL (SIH, the demo mission, 40 Hz flow) showed the estimate leaning on the IMU: EKF2
grows its velocity variance by (EKF2_ACC_NOISE x dt)^2 per EKF2_PREDICT_US step, so at
EKF2_OF_N_MIN = 0.15 rad/s and 1 m its flow gain is a few percent per sample, and part of
every flow innovation goes into its tilt and accelerometer-bias states. The simulated PX4
before this grew the variance by EKF2_ACC_NOISE^2 per *second* (100 x too much) and had no
tilt or bias state: it followed the flow within 0.05 s and its hold was ~10 x better than
SITL's. Deterministic (no noise, no threads, no clock): fast and not load-sensitive.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import pytest

from onboard_agent.sim.px4.estimator import HORIZON_S, Attitude, Estimator
from onboard_agent.sim.px4.params import PX4_DEFAULTS

DT = 0.005  # the simulated PX4's physics step
FLOW_DT = 0.025  # 40 Hz flow
LEVEL = Attitude(0.0, 0.0, 0.0)


def _flow(v_north: float, height: float = 1.0) -> SimpleNamespace:
    """OPTICAL_FLOW_RAD of a level vehicle moving north at ``v_north`` (m/s), yaw 0."""
    return SimpleNamespace(integration_time_us=int(FLOW_DT * 1e6), quality=255,
                           integrated_x=0.0, integrated_y=v_north * FLOW_DT / height,
                           integrated_xgyro=0.0, integrated_ygyro=0.0, distance=height)


def _step_response(n_min: float, seconds: float = 4.0,
                   tau_vel: float = 0.25) -> list[tuple[float, float]]:
    """(time after the step, estimated north velocity) for flow stepping 0 -> 0.1 m/s,
    after 20 s of hover on zero flow; IMU without noise or bias (true acceleration 0)."""
    params = dict(PX4_DEFAULTS)
    params["EKF2_OF_N_MIN"] = (n_min, params["EKF2_OF_N_MIN"][1])
    params["EKF2_OF_DELAY"] = (0.0, params["EKF2_OF_DELAY"][1])
    params["EKF2_TAU_VEL"] = (tau_vel, params["EKF2_TAU_VEL"][1])
    est = Estimator(params, (0.0, 0.0), 0.0, 0.0, 0.0, gyro_noise=0.0)
    out: list[tuple[float, float]] = []
    t, next_flow = 0.0, 0.0
    while t < 20.0 + seconds:
        t += DT
        est.predict(t, DT, (0.0, 0.0, 0.0), -1.0, False)
        if t >= next_flow:
            next_flow += FLOW_DT
            est.flow(_flow(0.1 if t >= 20.0 else 0.0), t, LEVEL, False)
        if t >= 20.0:
            out.append((t - 20.0, est.vn))
    return out


def _rise_time(resp: list[tuple[float, float]], share: float) -> float:
    return next((t for t, v in resp if v >= share * 0.1), math.inf)


def test_flow_gain_is_ekf2s_not_a_fast_follower() -> None:
    """At PX4's default flow noise the estimate needs about 0.6 s to take 63 % of a
    flow step (steady-state gain from EKF2's discrete process noise: EKF2_ACC_NOISE 0.35,
    EKF2_GYR_NOISE 0.015, EKF2_ACC_B_NOISE 0.003 per 10 ms); before, 0.05 s."""
    resp = _step_response(0.15)
    assert 0.4 <= _rise_time(resp, 0.63) <= 3.0


def test_lower_flow_noise_follows_flow_faster() -> None:
    """EKF2_OF_N_MIN 0.05 (what `batmobility px4 params` sets) weights flow ~9 x more, so
    the estimate follows sooner, as the SITL flights showed (loiter 0.023 m against
    0.056-0.078 m at 0.15)."""
    slow, fast = _rise_time(_step_response(0.15), 0.63), _rise_time(_step_response(0.05), 0.63)
    assert fast < 0.7 * slow


def test_a_flow_step_is_partly_explained_as_tilt_or_bias() -> None:
    """EKF2's tilt and bias states take a share of the innovations, so after the flow
    step the estimate overshoots the flow before settling (a second-order response): the
    hold's slow error in SITL."""
    resp = _step_response(0.15, seconds=8.0)
    assert max(v for _, v in resp) > 0.1 * 1.02
    assert resp[-1][1] == pytest.approx(0.1, abs=0.01)


def test_flow_waits_for_ekf2s_fusion_horizon() -> None:
    """EKF2 fuses at a horizon HORIZON_S behind the IMU (152 ms in PX4 SITL), so a flow
    step moves the estimate only once the horizon reaches its first sample (sample time
    arrival - 12.5 ms); the simulated PX4 before fused at arrival."""
    first = next(t for t, v in _step_response(0.05) if v > 0.001)
    assert HORIZON_S - 0.02 <= first <= HORIZON_S + 0.03


def test_output_predictor_tracks_the_delayed_state_with_ekf2_tau_vel() -> None:
    """What PX4's controllers read follows the delayed state through EKF2's output
    complementary filter (EKF2_TAU_VEL 0.25 s): slower than with a gain of one per step,
    the lag that added 2-4 mm/s of slow velocity error to SITL's hovers."""
    tight = _rise_time(_step_response(0.05, tau_vel=0.001), 0.63)
    default = _rise_time(_step_response(0.05), 0.63)
    assert default > tight + 0.1


def test_flow_during_a_climb_resplits_tilt_and_accelerometer_bias() -> None:
    """Flow measures the body-frame velocity: through EKF2's attitude a tilt error e reads
    a climb's vertical velocity as -e x v_down horizontally, so during a climb a flow
    innovation also moves the tilt apart from the accelerometer bias, which the velocity
    alone cannot tell apart (it sees g x tilt - bias). PX4 SITL: a take-off whose estimate
    ran 30-50 mm/s off before flow fusion started left EKF2's bias at (-13.0, +17.6) mm/s^2,
    from (+5.3, -1.9) (ulog of 2026-12-24 23:05; SIH's IMU has no bias); the simulated EKF2
    moved it by about 1 mm/s^2 and kept its levelling's split for the whole flight."""
    params = dict(PX4_DEFAULTS)
    params["EKF2_OF_N_MIN"] = (0.05, params["EKF2_OF_N_MIN"][1])  # `px4 params`

    def fly(v_down: float) -> Estimator:
        """1 s at 0.15 m on zero flow, then 2 s at ``v_down`` with the flow 30 mm/s north
        (an estimate that was off); the IMU biased 50 mm/s^2 north, so levelling left a tilt
        error of -bias / g and a bias estimate of 0."""
        est = Estimator(params, (0.05, 0.0), 0.0, 0.0, 0.0, gyro_noise=0.0)
        t, next_flow, pd = 0.0, 0.0, -0.15
        est.pd = pd  # the baro's height already settled
        while t < 3.0:
            t += DT
            pd += (v_down if t > 1.0 else 0.0) * DT
            est.predict(t, DT, (0.0, 0.0, 0.0), pd, False)
            if t >= next_flow:
                next_flow += FLOW_DT
                est.flow(_flow(0.03 if t > 1.0 else 0.0, -pd), t, LEVEL, False)
        return est

    hover, climb = fly(0.0), fly(-0.5)
    assert abs(hover.axes[0].bias) < 0.002  # m/s^2: the innovation went to velocity and tilt
    assert climb.axes[0].bias > 0.01  # the climb moved the split towards the bias
    assert abs(climb.axes[0].tilt_err) < abs(hover.axes[0].tilt_err)

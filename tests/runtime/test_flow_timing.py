"""EKF2 fuses each flow sample at the middle of the chirps its velocity came from.

PX4 places an OPTICAL_FLOW_RAD at its arrival - EKF2_OF_DELAY - integration_time / 2
(EKF2.cpp, estimator_interface.cpp). The agent used to declare one frame period and write one
frame period as the delay, for every source: a 40 Hz ego-motion velocity (one frame's chirps)
was placed 20 ms too early, a 15 Hz one 62 ms. Now the update carries the span of its chirps
and the delay is the latency after the last chirp. The middle is taken here from the
simulator's own chirp timing (``fmcw.chirp_times``), not from the profile's arithmetic.
"""

from __future__ import annotations

import numpy as np
import pytest

from onboard_agent.flight.params import LATENCY_MS, range_hold_s, recommended_for_profile
from onboard_agent.inference import flow_model
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.profile import load_profile
from onboard_agent.runtime.pipeline import DownwardPipeline
from onboard_agent.sim.px4.vehicle import TrueState
from onboard_agent.sim.radar.closed_loop import ClosedLoopRadars
from onboard_agent.sim.radar.fmcw import chirp_times, frame_start_s


@pytest.mark.parametrize("name", ["15hz", "40hz", "50hz"])
@pytest.mark.parametrize(("velocity", "source"), [("gated", "ego-motion"),
                                                  ("learned", "model")])
def test_ekf2_places_the_flow_at_the_middle_of_its_chirps(name: str, velocity: str,
                                                          source: str) -> None:
    prof = load_profile(name).with_velocity(velocity)
    radar = prof.down
    pipe = DownwardPipeline(prof, flow_model(prof))
    world = ClosedLoopRadars(prof, "carpet", "open", seed=0, budget_ms=0.0)
    asm = CubeAssembler(radar)
    period = radar.frame_period_ms * 1e-3
    params = {p.name: p.value for p in recommended_for_profile(prof)}
    n_frames = 2 * prof.fifo_loops // radar.loops_per_frame + 2
    # centre of each loop's chirps, s from frame 0
    per_loop = chirp_times(radar).reshape(radar.loops_per_frame, radar.num_tx).mean(axis=1)
    checked = 0
    for k in range(n_frames):
        t = k * period
        state = TrueState(t, (0.3 * t, 0.0, -1.0), (0.3, 0.0, 0.0), 0.0, 0.0, 0.0, 0.0, True)
        up = pipe.process(asm.frame_bytes(world.step(state)[0], k))
        if up.quality == 0:
            continue
        assert up.source == source
        loops = np.concatenate([frame_start_s(radar, j) + per_loop for j in range(k + 1)])
        used = loops[-radar.loops_per_frame:] if source == "ego-motion" else \
            loops[-prof.fifo_loops:]
        arrival = up.t + LATENCY_MS * 1e-3  # the last chirp's end, then the agent and link
        placed = arrival - params["EKF2_OF_DELAY"] * 1e-3 - round(up.window_s * 1e6) * 1e-6 / 2
        assert placed == pytest.approx(float(used.mean()), abs=1.5e-3)
        checked += 1
    assert checked >= 2


@pytest.mark.parametrize("setup", ["15hz", "40hz", "50hz"])
@pytest.mark.parametrize("name", ["15hz", "30hz", "40hz", "50hz"])
def test_the_range_delay_reaches_the_middle_of_the_newest_frame(setup: str, name: str) -> None:
    """On a PX4 set up for any profile, the range of every profile lands on the middle of
    its frame. Regression (2026-12-25): EKF2_RNG_DELAY followed the profile set up (15 Hz:
    38 ms, 40 Hz: 17 ms), so after ``profile auto`` switched 15 -> 40 Hz every range was
    placed 21 ms early, and the 40 Hz fast cruise read 15 % worse than on a 40 Hz setup."""
    params = {p.name: p.value for p in recommended_for_profile(load_profile(setup))}
    prof = load_profile(name)
    mid = float(chirp_times(prof.down).mean())
    end = prof.down.active_time_ms * 1e-3
    placed = end + LATENCY_MS * 1e-3 + range_hold_s(prof) - params["EKF2_RNG_DELAY"] * 1e-3
    assert placed == pytest.approx(mid, abs=1e-3)

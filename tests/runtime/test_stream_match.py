"""A radar stream must follow the profile's chirp design; calibration may differ."""

from __future__ import annotations

import pytest

from onboard_agent.errors import ConfigError
from onboard_agent.radar.profile import load_profile
from onboard_agent.runtime.pipeline import adopt_stream, stream_mismatch


def test_identical_stream_matches_and_keeps_profile() -> None:
    p = load_profile("40hz")
    assert stream_mismatch(p, "down", p.down) == []
    assert adopt_stream(p, "down", p.down) == p


def test_calibration_and_bias_come_from_the_stream() -> None:
    p = load_profile("30hz")
    calibrated = p.down.model_copy(update={
        "range_bias_m": -0.12, "rx_phase_comp": (0.9, 0.1) * 12, "required_range_m": None})
    adopted = adopt_stream(p, "down", calibrated)
    assert adopted.down.range_bias_m == -0.12
    assert adopted.down.rx_phase_comp == (0.9, 0.1) * 12
    assert adopted.down.required_range_m == p.down.required_range_m
    assert adopted.front == p.front


@pytest.mark.parametrize("field, value", [("samples", 128), ("idle_us", 100.0),
                                          ("loops_per_frame", 20), ("tx_order", [1, 4, 2])])
def test_chirp_differences_are_named(field: str, value: object) -> None:
    p = load_profile("40hz")
    other = p.down.model_copy(update={field: value})
    with pytest.raises(ConfigError) as err:
        adopt_stream(p, "down", other)
    assert field in str(err.value) and "40hz" in str(err.value)

"""Radar DSP: chirp FIFO, altitude, doppler-angle heatmaps, Capon range-angle maps, crops.

Public API::

    from onboard_agent.dsp import FlowProcessor, CaponProcessor
    flow = FlowProcessor(profile)        # downward radar, one per profile
    result = flow.update(cube)           # FlowHeatmap: heatmap (2, M, N), altitude, reason
    capon = CaponProcessor(profile)      # forward radar
    ra = capon.update(front_cube)        # RangeAngleHeatmap: ln-power map + 3 sector crops

Nothing here raises on bad frames: results carry ``valid`` and a ``reason``. The plain
reference implementations live in :mod:`onboard_agent.dsp.reference`; definitions, sign
conventions and axis orders are in docs/dsp.md.
"""

from onboard_agent.dsp.altitude import AltitudeEstimate, AltitudeLimits
from onboard_agent.dsp.capon import CAPON_STAGES, CaponProcessor, RangeAngleHeatmap
from onboard_agent.dsp.fifo import ChirpFifo
from onboard_agent.dsp.flow import FLOW_STAGES, FlowHeatmap, FlowProcessor

__all__ = [
    "CAPON_STAGES",
    "FLOW_STAGES",
    "AltitudeEstimate",
    "AltitudeLimits",
    "CaponProcessor",
    "ChirpFifo",
    "FlowHeatmap",
    "FlowProcessor",
    "RangeAngleHeatmap",
]

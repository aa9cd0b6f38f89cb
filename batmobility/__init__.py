"""BatMobility composition layer: the ``batmobility`` command, the demo, flight evaluation
and the benchmarks.

It composes the onboard agent (:mod:`onboard_agent`), its simulator and the ground station
(:mod:`groundstation`), so it lives in neither: both import nothing from here.
"""

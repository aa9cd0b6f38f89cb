"""Simulators, by what they simulate: ``radar/`` (FMCW physics, scenes, DCA1000 emulation,
``sim://``), ``px4/`` (the simulated PX4 vehicle), ``datasets/`` (generated datasets)."""

"""The radar simulator: FMCW physics, materials, surfaces and scenes, the ADC stage, trajectories,
the named scenes of ``sim://`` and its source, DCA1000 and TI-CLI emulators."""

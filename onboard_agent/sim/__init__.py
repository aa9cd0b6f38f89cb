"""Simulators: radar physics, DCA1000 emulation, the simulated PX4 vehicle, datasets."""

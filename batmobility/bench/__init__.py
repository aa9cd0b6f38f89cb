"""Benchmarks: the DSP, the receiver, the simulator, the agent and the ground station.

The ``batmobility bench ...`` commands (:mod:`batmobility.cli.bench`) run them; each module
here holds the measurement, the CLI only its arguments and printing.
"""

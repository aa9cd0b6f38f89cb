"""Learning: flow and collision networks, training, ONNX export, sweeps and evaluation.

torch is imported only inside this package (``models``, ``train``, ``export``, ``sweep``); the
flight path runs the exported ONNX files through :mod:`onboard_agent.inference`, which never
imports torch. ``data``, ``evaluate`` and ``ship`` (model cards) need only numpy and
matplotlib.
"""

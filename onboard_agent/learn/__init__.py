"""Learning: flow and collision networks, training, ONNX export and evaluation.

torch is imported only inside this package (``models``, ``train``, ``export``); the flight path
runs the exported ONNX files through :mod:`onboard_agent.inference`, which never imports torch.
``data`` and ``evaluate`` need only numpy (and matplotlib for the report figures).
"""

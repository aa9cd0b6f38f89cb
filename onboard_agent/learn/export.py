"""ONNX export of the flow and collision networks, with metadata the agent checks on load.

Graphs have one input and one output with a dynamic batch axis:

- flow: ``heatmap`` float32 (B, 2, M, N) -> ``velocity`` float32 (B, 2), m/s array frame;
- collision: ``crop`` float32 (B, 1, R, A), R and A dynamic -> ``logits`` float32 (B, 2)
  (index 1 = obstacle).

Metadata (``batmobility.*`` keys, read by :mod:`onboard_agent.inference`): task, profile,
arch, input shape, and free-form extras such as the data seed.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch
from torch import nn

FLOW_IO = ("heatmap", "velocity")
COLLISION_IO = ("crop", "logits")
OPSET = 17


def export_onnx(
    model: nn.Module,
    task: str,
    input_shape: tuple[int, int, int],
    path: Path,
    metadata: dict[str, str] | None = None,
) -> Path:
    """Write ``model`` (eval mode) for one sample shape (C, H, W) to ``path``; returns it."""
    if task not in ("flow", "collision"):
        raise ValueError(f"task {task!r}: must be 'flow' or 'collision'")
    in_name, out_name = FLOW_IO if task == "flow" else COLLISION_IO
    axes: dict[str, dict[int, str]] = {in_name: {0: "batch"}, out_name: {0: "batch"}}
    if task == "collision":
        axes[in_name].update({2: "range_bins", 3: "angle_bins"})
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    was_training = model.training
    model.eval()
    with warnings.catch_warnings():
        # The TorchScript exporter is deprecated in favour of one that needs onnxscript.
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            model,
            (torch.zeros((1, *input_shape)),),
            str(path),
            input_names=[in_name],
            output_names=[out_name],
            dynamic_axes=axes,
            opset_version=OPSET,
            dynamo=False,
        )
    model.train(was_training)
    proto = onnx.load(str(path))
    meta = {"task": task, "input_shape": "x".join(str(s) for s in input_shape)}
    meta.update(metadata or {})
    for key, value in meta.items():
        entry = proto.metadata_props.add()
        entry.key, entry.value = f"batmobility.{key}", str(value)
    onnx.checker.check_model(proto)
    onnx.save(proto, str(path))
    return path


def parity_error(model: nn.Module, path: Path, inputs: np.ndarray) -> float:
    """Largest |torch - onnxruntime| over ``inputs`` (B, C, H, W) for the exported ``path``."""
    model.eval()
    with torch.no_grad():
        ref = model(torch.from_numpy(np.ascontiguousarray(inputs, dtype=np.float32))).numpy()
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    name = sess.get_inputs()[0].name
    got = sess.run(None, {name: inputs.astype(np.float32)})[0]
    return float(np.max(np.abs(ref - got)))

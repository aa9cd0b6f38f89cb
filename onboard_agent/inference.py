"""onnxruntime inference for the flow and collision models (the flight path; never torch).

:func:`flow_model` and :func:`collision_model` return one cached :class:`OnnxModel` per model
file: the session is created once (per profile) and reused for every frame. Sessions are
tuned for the latency of one small input on a busy single-board computer: all graph
optimisations, sequential execution, one intra-op and one inter-op thread (the networks are
a few MFLOP; thread hand-off costs more than it saves, and the DSP shares the cores) and no
spin-waiting of idle threads.

The ONNX metadata written by ``onboard_agent.learn.export`` is checked on load: a file made
for another task, profile or input shape is a :class:`ConfigError`, not a silent guess.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import onnxruntime as ort

from onboard_agent.errors import ConfigError, UserError
from onboard_agent.paths import collision_model_file
from onboard_agent.radar.profile import Profile

COLLISION_MODEL = collision_model_file()
_CACHE: dict[tuple[str, str], OnnxModel] = {}
_LOCK = threading.Lock()


def latency_options(threads: int = 1) -> ort.SessionOptions:
    """Session options for low single-sample latency (see module doc)."""
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    opts.add_session_config_entry("session.inter_op.allow_spinning", "0")
    opts.log_severity_level = 3
    return opts


@dataclass
class OnnxModel:
    """One loaded model: a session plus what its metadata says about it."""

    path: Path
    session: ort.InferenceSession
    task: str
    metadata: dict[str, str]

    def __post_init__(self) -> None:
        self.input_name = self.session.get_inputs()[0].name
        self.output_name = self.session.get_outputs()[0].name

    def run(self, batch: np.ndarray) -> np.ndarray:
        """Raw network output for a float32 batch (B, C, H, W)."""
        x = np.ascontiguousarray(batch, dtype=np.float32)
        out = self.session.run([self.output_name], {self.input_name: x})[0]
        return np.asarray(out, dtype=np.float32)


def load_model(path: Path, task: str, threads: int = 1) -> OnnxModel:
    """Open ``path`` (no cache) and check that its metadata says ``task``."""
    path = Path(path)
    if not path.exists():
        raise ConfigError(
            f"model file not found; train one with `batmobility train` (task {task})",
            str(path),
        )
    try:
        sess = ort.InferenceSession(
            str(path), sess_options=latency_options(threads), providers=["CPUExecutionProvider"]
        )
    except Exception as exc:  # onnxruntime raises its own exception types for bad files
        raise ConfigError(f"not a loadable ONNX model ({exc})", str(path)) from None
    raw = sess.get_modelmeta().custom_metadata_map
    meta = {k.removeprefix("batmobility."): v for k, v in raw.items()}
    if meta.get("task") != task:
        raise ConfigError(
            f"metadata task is {meta.get('task')!r}, expected {task!r}", str(path)
        )
    return OnnxModel(path=path, session=sess, task=task, metadata=meta)


def _cached(path: Path, task: str) -> OnnxModel:
    key = (str(Path(path).resolve()), task)
    with _LOCK:
        if key not in _CACHE:
            _CACHE[key] = load_model(path, task)
        return _CACHE[key]


def _check_shape(name: str, got: tuple[int, ...], want: tuple[int, ...], source: str) -> None:
    if got != want:
        raise UserError(f"{source}: {name} shape {got} does not match the model's {want}")


class FlowModel:
    """Velocity from doppler-angle heatmaps for one profile (array frame, m/s)."""

    def __init__(self, profile: Profile, model: OnnxModel) -> None:
        self.profile = profile
        self.model = model
        self.input_shape = profile.heatmap_shape
        meta_profile = model.metadata.get("profile")
        serving = profile.model_profile or profile.name
        if meta_profile is not None and meta_profile != serving:
            raise ConfigError(
                f"model was trained for profile {meta_profile!r}, not {serving!r}",
                str(model.path),
            )
        shape = model.metadata.get("input_shape")
        want = "x".join(str(s) for s in self.input_shape)
        if shape is not None and shape != want:
            raise ConfigError(
                f"model input {shape} does not match profile {profile.name} heatmaps {want}",
                str(model.path),
            )

    def predict(self, heatmap: np.ndarray) -> np.ndarray:
        """(2, M, N) -> (2,) velocity (vx, vy) m/s; (B, 2, M, N) -> (B, 2)."""
        h = np.asarray(heatmap, dtype=np.float32)
        single = h.ndim == 3
        batch = h[None] if single else h
        _check_shape("heatmap", tuple(batch.shape[1:]), self.input_shape, "flow model input")
        if not np.all(np.isfinite(batch)):
            raise UserError("flow model input: heatmap holds NaN or infinite values")
        out = self.model.run(batch)
        return out[0] if single else out


class CollisionModel:
    """Obstacle probabilities for Capon range-angle sector crops."""

    def __init__(self, model: OnnxModel) -> None:
        self.model = model

    def probabilities(self, crops: np.ndarray) -> np.ndarray:
        """(S, 1, R, A) or (S, R, A) crops in [0, 1] -> (S,) p(obstacle within range)."""
        c = np.asarray(crops, dtype=np.float32)
        if c.ndim == 3:
            c = c[:, None]
        if c.ndim != 4 or c.shape[1] != 1:
            raise UserError(f"collision model input: crops shape {c.shape}, need (S, 1, R, A)")
        if not np.all(np.isfinite(c)):
            raise UserError("collision model input: crops hold NaN or infinite values")
        logits = self.model.run(c).astype(np.float64)
        logits -= logits.max(axis=1, keepdims=True)
        e = np.exp(logits)
        return (e[:, 1] / e.sum(axis=1)).astype(np.float32)


def flow_model(profile: Profile, path: Path | None = None) -> FlowModel:
    """The profile's flow model (``models/flow_<profile>.onnx`` by default), session cached."""
    return FlowModel(profile, _cached(path or profile.model_path, "flow"))


def collision_model(path: Path | None = None) -> CollisionModel:
    """The collision model (``models/collision.onnx`` by default), session cached."""
    return CollisionModel(_cached(path or COLLISION_MODEL, "collision"))

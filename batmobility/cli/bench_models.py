"""``batmobility bench models``: single-sample latency of every flow model and the collision
model, p50 / p99, against a plain reference session in the same process.

The tuned session is exactly what the agent runs (:func:`onboard_agent.inference.load_model`,
latency options); the reference is an onnxruntime session with default threading and graph
optimisations disabled. A model file missing from ``models/`` is exported from an untrained
network of the profile's architecture (same graph, same latency; needs torch) and marked so.
"""

from __future__ import annotations

import tempfile
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from batmobility.cli.bench import bench_group
from onboard_agent.paths import COLLISION_MODEL_NAME, MODELS, flow_model_name, model_file
from onboard_agent.radar.profile import available_profiles, load_profile


def _percentiles(fn: Callable[[], object], runs: int) -> tuple[float, float]:
    for _ in range(max(10, runs // 20)):
        fn()
    t = np.empty(runs)
    for i in range(runs):
        t0 = time.perf_counter()
        fn()
        t[i] = time.perf_counter() - t0
    return float(np.percentile(t, 50) * 1e3), float(np.percentile(t, 99) * 1e3)


def _untrained(task: str, arch: str, shape: tuple[int, int, int], folder: Path, name: str,
               profile: str) -> Path:
    try:
        from onboard_agent.learn.export import export_onnx
        from onboard_agent.learn.models import build_collision_model, build_flow_model
    except ImportError as exc:  # torch not installed (flight image)
        raise FileNotFoundError(f"{name}.onnx missing and torch unavailable ({exc})") from None
    model = build_flow_model(arch) if task == "flow" else build_collision_model(arch)
    return export_onnx(model, task, shape, folder / f"{name}.onnx",
                       {"profile": profile, "arch": arch})


def models_command(
    profile: Annotated[list[str] | None, typer.Option("--profile", "-p")] = None,
    models: Annotated[Path, typer.Option(help="folder with the ONNX files")] = MODELS,
    runs: Annotated[int, typer.Option(help="timed single-sample runs per model")] = 500,
) -> None:
    """p50 / p99 single-sample latency per model and the speed-up over a plain session."""
    import onnxruntime as ort

    from onboard_agent.dsp.capon import collision_input_shape
    from onboard_agent.inference import load_model

    names = list(profile or available_profiles())
    rng = np.random.default_rng(0)
    plain = ort.SessionOptions()
    plain.graph_optimization_level = ort.GraphOptimizationLevel.ORT_DISABLE_ALL
    print(f"{'model':<16}{'weights':<11}{'input':<11}{'p50 ms':>9}{'p99 ms':>9}"
          f"{'ref p50':>9}{'ref p99':>9}{'speed-up p50':>14}")
    with tempfile.TemporaryDirectory() as tmp:
        jobs: list[tuple[str, str, str, tuple[int, int, int], str]] = [
            (flow_model_name(n), "flow", load_profile(n).model, load_profile(n).heatmap_shape, n)
            for n in names
        ]
        crop = collision_input_shape(load_profile("40hz"))
        jobs.append((COLLISION_MODEL_NAME, "collision", "micro", crop, "40hz"))
        for name, task, arch, shape, prof in jobs:
            path = model_file(name, models)
            weights = "trained"
            if not path.exists():
                try:
                    path = _untrained(task, arch, shape, Path(tmp), name, prof)
                except FileNotFoundError as exc:
                    print(f"{name:<16}skipped: {exc}")
                    continue
                weights = "untrained"
            tuned = load_model(path, task)
            ref = ort.InferenceSession(str(path), sess_options=plain,
                                       providers=["CPUExecutionProvider"])
            meta_shape = tuned.metadata.get("input_shape")
            dims = [int(s) for s in meta_shape.split("x")] if meta_shape else list(shape)
            x = rng.uniform(0, 1, (1, *dims)).astype(np.float32)
            feed = {ref.get_inputs()[0].name: x}
            p50, p99 = _percentiles(partial(tuned.run, x), runs)
            r50, r99 = _percentiles(partial(ref.run, None, feed), runs)
            print(f"{name:<16}{weights:<11}{'x'.join(map(str, dims)):<11}{p50:>9.3f}{p99:>9.3f}"
                  f"{r50:>9.3f}{r99:>9.3f}{r50 / p50:>13.2f}x")
    print(f"\nreference: onnxruntime {ort.__version__}, default threads, graph optimisation "
          f"off; tuned: 1 thread, all optimisations, no spinning")


def register(app: typer.Typer) -> None:
    bench_group(app).command("models")(models_command)

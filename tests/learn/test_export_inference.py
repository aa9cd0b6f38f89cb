"""ONNX export parity with torch, and the torch-free inference module."""

from __future__ import annotations

import pytest

pytest.importorskip("torch", reason="torch (the `train` extra) is not installed")

import subprocess
import sys
from pathlib import Path

import numpy as np
import torch

from onboard_agent.errors import ConfigError, UserError
from onboard_agent.inference import collision_model, flow_model, latency_options, load_model
from onboard_agent.learn.data import load_collision_split, load_flow_split
from onboard_agent.learn.export import export_onnx, parity_error
from onboard_agent.learn.models import build_collision_model, build_flow_model
from onboard_agent.radar.profile import FLOW_MODELS, load_profile


def _randomise_bn(model: torch.nn.Module) -> None:
    """Non-trivial BatchNorm statistics and weights, so parity checks the whole graph."""
    g = torch.Generator().manual_seed(0)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            assert m.running_mean is not None and m.running_var is not None
            m.running_mean.copy_(torch.randn(m.num_features, generator=g) * 0.1)
            m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
            m.weight.data.copy_(torch.rand(m.num_features, generator=g) + 0.5)


@pytest.mark.parametrize("arch", FLOW_MODELS)
def test_flow_parity_on_heatmaps(arch: str, data_root: Path, tmp_path: Path) -> None:
    model = build_flow_model(arch)
    _randomise_bn(model)
    hm = load_flow_split(data_root, "50hz", "val").heatmaps[:16]
    if arch in ("mini", "resnet18"):  # 12-row maps are below their 16 x 16 minimum
        hm = np.concatenate([hm, hm], axis=2)
    path = export_onnx(model, "flow", hm.shape[1:], tmp_path / f"{arch}.onnx")
    assert parity_error(model, path, hm) < 1e-4


def test_trained_flow_parity_and_inference(flow_run, data_root: Path, profile) -> None:
    model = build_flow_model("nano")
    model.load_state_dict(torch.load(flow_run.run_dir / "model.pt"))
    split = load_flow_split(data_root, "50hz", "test")
    assert parity_error(model, flow_run.onnx_path, split.heatmaps) < 1e-4
    fm = flow_model(profile, flow_run.onnx_path)
    assert flow_model(profile, flow_run.onnx_path).model is fm.model  # one session, cached
    with torch.no_grad():
        ref = model.eval()(torch.from_numpy(split.heatmaps[:5])).numpy()
    np.testing.assert_allclose(fm.predict(split.heatmaps[:5]), ref, atol=1e-4)
    one = fm.predict(split.heatmaps[0])
    assert one.shape == (2,)
    np.testing.assert_allclose(one, ref[0], atol=1e-4)


def test_collision_parity_dynamic_crops(collision_run, data_root: Path) -> None:
    model = build_collision_model()
    model.load_state_dict(torch.load(collision_run.run_dir / "model.pt"))
    crops = load_collision_split(data_root, "40hz", "test").crops[:12]
    assert parity_error(model, collision_run.onnx_path, crops) < 1e-4
    wider = np.concatenate([crops, crops[..., :1]], axis=-1)  # 31-column centre sector
    assert parity_error(model, collision_run.onnx_path, wider) < 1e-4
    p = collision_model(collision_run.onnx_path).probabilities(crops)
    with torch.no_grad():
        ref = torch.softmax(model.eval()(torch.from_numpy(crops)), dim=1)[:, 1].numpy()
    np.testing.assert_allclose(p, ref, atol=1e-5)
    assert np.all((p >= 0) & (p <= 1))


def test_metadata_and_input_checks(flow_run, collision_run, profile, data_root: Path) -> None:
    with pytest.raises(ConfigError, match="trained for profile '50hz', not '40hz'"):
        flow_model(load_profile("40hz"), flow_run.onnx_path)
    with pytest.raises(ConfigError, match="metadata task is 'collision', expected 'flow'"):
        load_model(collision_run.onnx_path, "flow")
    with pytest.raises(ConfigError, match="model file not found"):
        load_model(Path("/nonexistent/flow_x.onnx"), "flow")
    fm = flow_model(profile, flow_run.onnx_path)
    with pytest.raises(UserError, match=r"heatmap shape \(2, 24, 24\) does not match"):
        fm.predict(np.zeros((2, 24, 24), np.float32))
    bad = np.zeros((2, 12, 24), np.float32)
    bad[0, 0, 0] = np.nan
    with pytest.raises(UserError, match="NaN"):
        fm.predict(bad)


def test_latency_options() -> None:
    opts = latency_options()
    assert opts.intra_op_num_threads == 1 and opts.inter_op_num_threads == 1


def test_inference_module_never_imports_torch() -> None:
    code = ("import sys; import onboard_agent.inference, onboard_agent.dsp.flow_quality, "
            "onboard_agent.learn.evaluate, onboard_agent.learn.ship, batmobility.cli; "
            "print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True)
    assert out.stdout.strip() == "False"

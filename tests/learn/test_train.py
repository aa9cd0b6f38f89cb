"""Training runs on fake contract-format data: run folder, learning, checks on bad data."""

from __future__ import annotations

import pytest

pytest.importorskip("torch", reason="torch (the `train` extra) is not installed")

import json
from pathlib import Path
from typing import Any

import numpy as np
from fakedata import make_flow_split

from onboard_agent.errors import UserError
from onboard_agent.learn.data import load_collision_split, load_flow_split
from onboard_agent.learn.train import TrainConfig, new_run_dir, train


def test_flow_run_folder_and_learning(flow_run, data_root: Path) -> None:
    run = flow_run.run_dir
    for f in ("config.json", "metrics.json", "curves.png", "model.pt", "model.onnx"):
        assert (run / f).stat().st_size > 0, f
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["seed"] == 3 and cfg["arch"] == "nano"
    met = json.loads((run / "metrics.json").read_text())
    assert met["counts"] == {"train": 384, "val": 128, "test": 128}
    assert met["data_meta"]["seed"] == 11
    assert len(met["history"]) == met["epochs_run"] >= met["best_epoch"] >= 1
    best = min(h["val_velocity_rmse_m_s"] for h in met["history"])
    assert met["val"]["velocity_rmse_m_s"] == pytest.approx(best, rel=1e-4)
    # It must beat the best constant predictor (the mean velocity) by a wide margin.
    val = load_flow_split(data_root, "50hz", "val")
    const_rmse = float(np.sqrt(((val.velocity - val.velocity.mean(0)) ** 2).mean()))
    assert met["val"]["velocity_rmse_m_s"] < 0.6 * const_rmse
    assert met["test"]["velocity_rmse_m_s"] < 0.7 * const_rmse


def test_collision_run_learns(collision_run) -> None:
    assert collision_run.val_metric >= 0.9
    assert collision_run.test_metrics["accuracy"] >= 0.9
    assert len(collision_run.history) <= 20


def test_flow_loss_on_angular_flow_and_early_stop(data_root: Path, tmp_path: Path) -> None:
    cfg = TrainConfig(task="flow", profile="50hz", arch="nano", data_root=data_root,
                      runs_root=tmp_path, epochs=50, lr=1e-7, patience=2, loss="flow",
                      batch_size=128, progress=False)
    res = train(cfg)
    assert res.stopped.startswith("early stop")
    assert len(res.history) < 50
    assert res.val_metric == pytest.approx(
        json.loads((res.run_dir / "metrics.json").read_text())["val"]["flow_rmse_rad_s"])


def _write(path: Path, **arrays: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, **arrays)


def test_bad_datasets_are_user_errors(tmp_path: Path, profile) -> None:
    with pytest.raises(UserError, match=r"flow_50hz/train.npz: dataset split not found"):
        load_flow_split(tmp_path, "50hz", "train")
    good = make_flow_split(profile, 4, seed=0)
    _write(tmp_path / "flow_50hz" / "train.npz", **dict(good, surface_class=np.array(["x"] * 4)))
    with pytest.raises(UserError, match="surface_class 'x' is not one of rough"):
        load_flow_split(tmp_path, "50hz", "train")
    _write(tmp_path / "flow_50hz" / "val.npz", **dict(good, heatmaps=good["heatmaps"] * 3))
    with pytest.raises(UserError, match=r"'heatmaps' maximum .* exceeds 1"):
        load_flow_split(tmp_path, "50hz", "val")
    _write(tmp_path / "flow_50hz" / "test.npz", **dict(good, velocity=good["velocity"][:3]))
    with pytest.raises(UserError, match="'velocity' has 3 rows, the split has 4"):
        load_flow_split(tmp_path, "50hz", "test")
    crops = np.zeros((2, 1, 4, 4), np.float32)
    _write(tmp_path / "collision_40hz" / "train.npz", crops=crops,
           label=np.array([0, 2]), sector=np.array(["left"] * 2),
           material=np.array(["wall"] * 2))
    with pytest.raises(UserError, match="label holds values other than 0 and 1"):
        load_collision_split(tmp_path, "40hz", "train")
    _write(tmp_path / "collision_40hz" / "val.npz", crops=crops, label=np.array([0, 1]),
           sector=np.array(["left"] * 2), material=np.array(["wall"] * 2))
    assert np.isnan(load_collision_split(tmp_path, "40hz", "val").distance).all()  # older file
    with pytest.raises(UserError, match="split 'dev'"):
        load_flow_split(tmp_path, "50hz", "dev")


def test_config_limits_name_the_field() -> None:
    with pytest.raises(ValueError, match="batch_size"):
        TrainConfig(task="flow", profile="40hz", arch="micro", batch_size=0)


def test_angle_mirror_augmentation_flips_columns_and_negates_velocity(data_root: Path) -> None:
    import torch

    from onboard_agent.learn.train import _Flow

    task = _Flow(TrainConfig(task="flow", profile="50hz", arch="nano", data_root=data_root,
                             augment=True))
    orig = tuple(t[:64].clone() for t in task.tensors("train"))
    batch = tuple(t.clone() for t in orig)
    task.augment(batch, torch.Generator().manual_seed(0))
    x0, v0, _, f0 = orig
    x, v, _, f = batch
    for c in range(2):
        flipped = v[:, c] == -v0[:, c]
        assert 0 < int(flipped.sum()) < 64  # about half, drawn per axis
        assert torch.equal(x[flipped, c], torch.flip(x0[flipped, c], dims=(-1,)))
        assert torch.equal(x[~flipped, c], x0[~flipped, c])
        assert torch.equal(f[flipped, c], -f0[flipped, c])


def test_collision_gain_augmentation_shifts_each_crop_by_a_gain_in_range(
        data_root: Path) -> None:
    import math

    import torch

    from onboard_agent.dsp.capon import CROP_LOG_RANGE
    from onboard_agent.learn.train import COLLISION_GAIN_DB, _Collision

    task = _Collision(TrainConfig.collision_defaults("40hz", data_root=data_root, augment=True))
    x0, y0 = (t[:64].clone() for t in task.tensors("train"))
    x0 = x0.clamp(0.2, 0.8)  # away from the clip so every pixel shows the shift
    batch = (x0.clone(), y0.clone())
    task.augment(batch, torch.Generator().manual_seed(0))
    x, y = batch
    shift = (x - x0).flatten(1)
    assert torch.allclose(shift, shift[:, :1].expand_as(shift), atol=1e-6)  # one gain per crop
    per_db = math.log(10.0) / 10.0 / (CROP_LOG_RANGE[1] - CROP_LOG_RANGE[0])
    gain_db = shift[:, 0] / per_db
    assert float(gain_db.min()) >= COLLISION_GAIN_DB[0] - 1e-3
    assert float(gain_db.max()) <= COLLISION_GAIN_DB[1] + 1e-3
    assert float(gain_db.std()) > 1.0  # drawn per crop, not one gain for the batch
    assert torch.equal(y, y0)


def test_collision_mirror_flips_the_angle_columns_of_about_half_the_crops(
        data_root: Path) -> None:
    import torch

    from onboard_agent.learn.train import _Collision

    task = _Collision(TrainConfig.collision_defaults("40hz", data_root=data_root, mirror=True))
    x0, y0 = (t[:64].clone() for t in task.tensors("train"))
    batch = (x0.clone(), y0.clone())
    task.mirror(batch, torch.Generator().manual_seed(0))
    x, y = batch
    flipped = torch.tensor([not torch.equal(x[i], x0[i]) for i in range(64)])
    assert 16 < int(flipped.sum()) < 48
    assert torch.equal(x[flipped], x0[flipped].flip(dims=(3,)))
    assert torch.equal(y, y0)
    with pytest.raises(ValueError, match="mirror: collision only"):
        TrainConfig(task="flow", profile="40hz", arch="micro", mirror=True)


def test_lr_drops_on_a_validation_plateau(data_root: Path, tmp_path: Path) -> None:
    cfg = TrainConfig(task="flow", profile="50hz", arch="nano", data_root=data_root,
                      runs_root=tmp_path, epochs=7, lr=1e-6, lr_plateau=0.1, patience=100,
                      batch_size=128, progress=False)
    lrs = [h["lr"] for h in train(cfg).history]
    assert lrs[0] == pytest.approx(1e-6)
    assert lrs[-1] == pytest.approx(1e-7)  # 5 epochs without improvement, then x 0.1


def test_runs_started_in_the_same_second_get_their_own_folders(tmp_path: Path) -> None:
    dirs = [new_run_dir(tmp_path / "runs", "flow_50hz") for _ in range(5)]
    assert len({d.name for d in dirs}) == 5
    assert all(d.is_dir() and d.name.startswith("flow_50hz-") for d in dirs)


def test_device_auto_is_the_cpu_without_a_gpu_and_cuda_must_exist() -> None:
    import torch

    from onboard_agent.learn.train import resolve_device

    assert resolve_device("cpu") == "cpu"
    if torch.cuda.is_available():
        assert resolve_device("auto") == "cuda"
    else:
        assert resolve_device("auto") == "cpu"
        with pytest.raises(UserError, match="torch sees no CUDA GPU"):
            resolve_device("cuda")


@pytest.mark.skipif("not __import__('torch').cuda.is_available()", reason="no CUDA GPU")
@pytest.mark.parametrize("task", ["flow", "collision"])
def test_cpu_and_gpu_losses_agree(task: str, data_root: Path, tmp_path: Path) -> None:
    """Same seeds on both devices: the training loss of two epochs (a few batches each, with
    the augmentations that draw random numbers) agrees to float rounding."""
    kw: dict[str, Any] = {"data_root": data_root, "epochs": 2, "batch_size": 64,
                          "lr": 1e-3, "augment": True, "progress": False, "seed": 4}
    losses = {}
    for device in ("cpu", "cuda"):
        kw["runs_root"] = tmp_path / device
        cfg = (TrainConfig(task="flow", profile="50hz", arch="nano", device=device, **kw)
               if task == "flow" else
               TrainConfig.collision_defaults("40hz", mirror=True, device=device, **kw))
        res = train(cfg)
        losses[device] = [h["train_loss"] for h in res.history]
        assert json.loads((res.run_dir / "metrics.json").read_text())["device"] \
            .startswith(device)
    assert losses["cuda"] == pytest.approx(losses["cpu"], rel=2e-3)

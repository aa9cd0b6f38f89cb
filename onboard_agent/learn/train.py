"""Training the flow and collision networks with the paper's recipe (Sec. 4.2, 4.3).

Defaults: Adam, lr 1e-4, batch 128, the checkpoint with the best validation metric kept;
optionally (``lr_plateau``) the learning rate drops by that factor after 4 epochs without
validation improvement.
Flow: RMSE loss on velocity (m/s, array frame) or, with ``loss = "flow"``, on the angular
flow ``arctan(v / h)`` (rad/s, h = the DSP's radar altitude clamped to >= 0.1 m, against
``arctan(flow)`` of the ground truth; the true altitude stands in where the DSP's is invalid);
validation metric = RMSE of the same quantity.
Collision: cross-entropy, at most 20 epochs, validation metric = accuracy. Both stop early
after ``patience`` epochs without improvement or when ``time_budget_s`` is spent.

Augmentation (flow, off by default): per axis with probability 0.5 the angle columns of that
channel are mirrored and that velocity component negated. ``v_r = -v sin(theta)`` is odd in
theta, but the TDM array is not mirror-symmetric: the elements of each sub-array come from two
TX slots, and the motion-induced phase between slots (4 pi v_r T_c / lambda, ~0.6 rad at 1 m/s)
skews the angle spectrum per doppler bin in a direction fixed by the layout. Mirrored maps are
therefore not what the radar sees; on the simulator's 40hz data (same lr 1e-3, same data) the
augmentation made the test median flow error 1.6x worse (0.073 vs 0.047 rad/s) and the
training-set median velocity error 3.6x worse (0.168 vs 0.047 m/s on X), so it is opt-in.
Augmentation (collision, off by default): each crop's power is scaled by a random gain in
:data:`COLLISION_GAIN_DB` (weaker returns than the scene drew: materials, aspect angles and
radars vary more than the simulator's jitter).

Before each validation the BatchNorm statistics are recomputed over up to 2048 training
samples with the current weights (see :func:`_recalibrate_bn`).

Every run writes a folder ``<runs>/<name>-<UTC time>/`` with ``config.json`` (with the seed),
``metrics.json`` (per-epoch history, best epoch, validation and test metrics, data meta),
``curves.png``, ``model.pt`` (best state dict) and ``model.onnx``.
"""

from __future__ import annotations

import json
import math
import time
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, Literal

import numpy as np
import torch
from pydantic import BaseModel, ConfigDict, Field, model_validator
from torch import nn
from tqdm import tqdm

from onboard_agent.dsp.capon import CROP_LOG_RANGE
from onboard_agent.errors import UserError
from onboard_agent.learn.data import (
    DEFAULT_ROOT,
    SPLITS,
    collision_dir,
    flow_dir,
    load_collision_split,
    load_flow_split,
    read_meta,
)
from onboard_agent.learn.export import export_onnx
from onboard_agent.learn.models import (
    COLLISION_DEFAULT_ARCH,
    build_collision_model,
    build_flow_model,
)

MIN_ALTITUDE_M = 0.1  # the clamp of the radar altitude in arctan(v / h)
DEFAULT_RUNS = Path("data/runs")
BN_SAMPLES = 2048  # training samples the BatchNorm statistics are recomputed on
COLLISION_GAIN_DB = (-8.0, 3.0)  # range of the collision augmentation's random gain, dB
MIN_REL_IMPROVEMENT = 1e-3  # a validation score must drop by 0.1 % to count as better


class TrainConfig(BaseModel):
    """One training run. Units: seconds, learning rate per step."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    task: Literal["flow", "collision"]
    profile: str = Field(description="profile name; selects the dataset folder")
    arch: str = Field(description="flow: Profile.model; collision: trunk architecture")
    data_root: Path = DEFAULT_ROOT
    runs_root: Path = DEFAULT_RUNS
    epochs: int = Field(default=60, ge=1, le=1000)
    batch_size: int = Field(default=128, ge=1, le=4096)
    lr: float = Field(default=1e-4, gt=0, le=1.0)
    lr_plateau: float = Field(
        default=0.0, ge=0, lt=1,
        description="0: constant lr (paper); else multiply lr by this after 4 epochs "
        "without validation improvement",
    )
    loss: Literal["velocity", "flow"] = "velocity"
    patience: int = Field(default=12, ge=1, le=1000, description="epochs without improvement")
    augment: bool = False
    mirror: bool = Field(
        default=False,
        description="collision: mirror each crop's angle columns with p = 0.5 (a left-sector "
        "crop becomes the right-sector crop of the mirrored scene; the label is unchanged)",
    )
    weight_decay: float = Field(default=0.0, ge=0, le=1.0,
                                description="decoupled weight decay (AdamW); 0: Adam (paper)")
    seed: int = Field(default=1, ge=0)
    threads: int = Field(
        default=1, ge=1, le=64,
        description="torch intra-op threads (1: OpenMP spin-waits make 2+ threads several times "
        "slower on a shared 2-core machine)",
    )
    time_budget_s: float = Field(default=420.0, gt=0, description="wall-clock cap per run")
    device: Literal["cpu", "cuda", "auto"] = Field(
        default="cpu", description="auto: CUDA when torch sees a GPU, else the CPU (same "
        "seeds either way; the numbers agree to float rounding, not bit for bit)",
    )
    progress: bool = True

    @model_validator(mode="after")
    def _mirror_is_collision_only(self) -> TrainConfig:
        if self.mirror and self.task != "collision":
            raise ValueError("mirror: collision only (flow's --augment mirrors and negates "
                             "the velocity)")
        return self

    @classmethod
    def collision_defaults(cls, profile: str, **kw: Any) -> TrainConfig:
        """The paper's collision recipe: <= 20 epochs, cross-entropy."""
        base: dict[str, Any] = {"task": "collision", "profile": profile,
                                "arch": COLLISION_DEFAULT_ARCH, "epochs": 20, "patience": 5}
        base.update(kw)
        return cls(**base)

    @property
    def name(self) -> str:
        return f"flow_{self.profile}" if self.task == "flow" else "collision"


@dataclass
class TrainResult:
    """Where a run went and what it reached."""

    run_dir: Path
    onnx_path: Path
    best_epoch: int
    val_metric: float
    test_metrics: dict[str, float]
    history: list[dict[str, float]] = field(default_factory=list)
    stopped: str = "epochs"


def _angular(v: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
    return torch.atan(v / torch.clamp(h, min=MIN_ALTITUDE_M)[:, None])


class _Flow:
    """Flow task: tensors, loss and metrics."""

    def __init__(self, cfg: TrainConfig) -> None:
        self.cfg = cfg
        self.splits = {s: load_flow_split(cfg.data_root, cfg.profile, s) for s in SPLITS}
        shapes = {s: sp.heatmap_shape for s, sp in self.splits.items()}
        if len(set(shapes.values())) != 1:
            raise UserError(f"{cfg.data_root}: heatmap shapes differ between splits: {shapes}")
        self.input_shape = self.splits["train"].heatmap_shape
        self.meta = read_meta(flow_dir(cfg.data_root, cfg.profile))

    def model(self) -> nn.Module:
        return build_flow_model(self.cfg.arch)

    def tensors(self, split: str) -> tuple[torch.Tensor, ...]:
        sp = self.splits[split]
        h = np.where(sp.altitude_valid, sp.altitude_radar, sp.altitude).astype(np.float32)
        return (torch.from_numpy(sp.heatmaps), torch.from_numpy(sp.velocity),
                torch.from_numpy(h), torch.from_numpy(sp.flow))

    def loss(self, out: torch.Tensor, batch: tuple[torch.Tensor, ...]) -> torch.Tensor:
        _, vel, h, flow = batch
        err = _angular(out, h) - torch.atan(flow) if self.cfg.loss == "flow" else out - vel
        return torch.sqrt(torch.mean(err**2) + 1e-12)

    def augment(self, batch: tuple[torch.Tensor, ...], gen: torch.Generator) -> None:
        x, vel, _, flow = batch
        flip = (torch.rand((x.shape[0], 2), generator=gen) < 0.5).to(x.device)
        for c in range(2):
            idx = flip[:, c]
            if idx.any():
                x[idx, c] = torch.flip(x[idx, c], dims=(-1,))
                vel[idx, c] = -vel[idx, c]
                flow[idx, c] = -flow[idx, c]

    def metrics(self, out: torch.Tensor, batch: tuple[torch.Tensor, ...]) -> dict[str, float]:
        _, vel, h, flow = batch
        v_rmse = torch.sqrt(torch.mean((out - vel) ** 2)).item()
        f_err = out / torch.clamp(h, min=MIN_ALTITUDE_M)[:, None] - flow
        return {
            "velocity_rmse_m_s": v_rmse,
            "flow_rmse_rad_s": torch.sqrt(torch.mean(f_err**2)).item(),
            "flow_median_abs_rad_s": torch.median(torch.abs(f_err)).item(),
        }

    def select(self, m: dict[str, float]) -> float:
        """Lower is better."""
        return m["flow_rmse_rad_s"] if self.cfg.loss == "flow" else m["velocity_rmse_m_s"]


class _Collision:
    """Collision task: tensors, loss and metrics."""

    def __init__(self, cfg: TrainConfig) -> None:
        self.cfg = cfg
        self.splits = {
            s: load_collision_split(cfg.data_root, cfg.profile, s) for s in SPLITS
        }
        self.input_shape = self.splits["train"].crop_shape
        self.meta = read_meta(collision_dir(cfg.data_root, cfg.profile))
        self.ce = nn.CrossEntropyLoss()

    def model(self) -> nn.Module:
        return build_collision_model(self.cfg.arch)

    def tensors(self, split: str) -> tuple[torch.Tensor, ...]:
        sp = self.splits[split]
        return (torch.from_numpy(sp.crops), torch.from_numpy(sp.label))

    def loss(self, out: torch.Tensor, batch: tuple[torch.Tensor, ...]) -> torch.Tensor:
        return self.ce(out, batch[1])

    def augment(self, batch: tuple[torch.Tensor, ...], gen: torch.Generator) -> None:
        # A gain change of g dB (material, aspect, radar) shifts ln-power by g ln(10) / 10, i.e.
        # the crop pixels by that over the crop window; clipped to [0, 1] as the DSP clips.
        x = batch[0]
        lo, hi = COLLISION_GAIN_DB
        g = (lo + (hi - lo) * torch.rand((x.shape[0], 1, 1, 1), generator=gen)).to(x.device)
        x.add_(g * (math.log(10.0) / 10.0) / (CROP_LOG_RANGE[1] - CROP_LOG_RANGE[0]))
        x.clamp_(0.0, 1.0)

    def mirror(self, batch: tuple[torch.Tensor, ...], gen: torch.Generator) -> None:
        # The forward array is a uniform line, so the Capon map of the mirrored scene is the
        # map mirrored in angle; the crops are padded on their outer side (see
        # CaponProcessor.model_input), so a mirrored left crop has the right crop's layout.
        x = batch[0]
        flip = (torch.rand(x.shape[0], generator=gen) < 0.5).to(x.device)
        x[flip] = x[flip].flip(dims=(3,))

    def metrics(self, out: torch.Tensor, batch: tuple[torch.Tensor, ...]) -> dict[str, float]:
        label = batch[1]
        return {
            "cross_entropy": self.ce(out, label).item(),
            "accuracy": (out.argmax(dim=1) == label).float().mean().item(),
        }

    def select(self, m: dict[str, float]) -> float:
        return 1.0 - m["accuracy"] + 1e-3 * m["cross_entropy"]


def _recalibrate_bn(model: nn.Module, x: torch.Tensor, batch: int) -> None:
    """Replace BatchNorm running statistics by exact averages over the inputs ``x``.

    The exponential running averages lag behind fast-changing weights when an epoch has only
    a few batches, which makes eval-mode outputs collapse; evaluating with statistics of the
    current weights removes that train/eval mismatch.
    """
    bns = [m for m in model.modules() if isinstance(m, nn.BatchNorm2d)]
    saved = [m.momentum for m in bns]
    for m in bns:
        m.reset_running_stats()
        m.momentum = None  # cumulative average
    model.train()
    with torch.no_grad():
        for i in range(0, x.shape[0], batch):
            model(x[i : i + batch])
    for m, mom in zip(bns, saved, strict=True):
        m.momentum = mom


def _predict(model: nn.Module, x: torch.Tensor, batch: int = 512) -> torch.Tensor:
    model.eval()
    with torch.no_grad():
        return torch.cat([model(x[i : i + batch]) for i in range(0, x.shape[0], batch)])


def _plot_curves(history: list[dict[str, float]], metric: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    epochs = [h["epoch"] for h in history]
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot(epochs, [h["train_loss"] for h in history], label="train loss")
    ax.plot(epochs, [h[f"val_{metric}"] for h in history], label=f"val {metric}")
    ax.set_xlabel("epoch")
    ax.set_yscale("log")
    ax.grid(True, alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def new_run_dir(root: Path, name: str) -> Path:
    """Create and return ``root/<name>-<UTC start, s>``, or ``...-2``, ``-3`` ... when a run
    of the same name started in the same second (runs started side by side)."""
    root.mkdir(parents=True, exist_ok=True)
    base = f"{name}-{datetime.now(UTC).strftime('%Y%m%d-%H%M%S')}"
    for k in range(1, 1000):
        run_dir = root / (base if k == 1 else f"{base}-{k}")
        try:
            run_dir.mkdir()
        except FileExistsError:
            continue
        return run_dir
    raise UserError(f"{root}: 999 runs named {base} already")


def resolve_device(device: str) -> str:
    """``cpu`` or ``cuda`` for a :attr:`TrainConfig.device` (``auto``: CUDA when torch sees a
    GPU); ``cuda`` without one is a :class:`UserError`."""
    if device == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    if device == "cuda" and not torch.cuda.is_available():
        raise UserError("--device cuda: torch sees no CUDA GPU here (use --device auto or cpu)")
    return device


def train(cfg: TrainConfig) -> TrainResult:
    """Run one training job (see module doc); returns the run folder and metrics."""
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    device = torch.device(resolve_device(cfg.device))
    task: _Flow | _Collision = _Flow(cfg) if cfg.task == "flow" else _Collision(cfg)
    model = task.model().to(device)
    train_t, val_t, test_t = (tuple(t.to(device) for t in task.tensors(s)) for s in SPLITS)
    n = train_t[0].shape[0]
    if n == 0 or val_t[0].shape[0] == 0:
        raise UserError(f"{cfg.data_root}: {cfg.name} train and val splits must not be empty")
    run_dir = new_run_dir(Path(cfg.runs_root), cfg.name)
    (run_dir / "config.json").write_text(cfg.model_dump_json(indent=2))

    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    plateau = None
    if cfg.lr_plateau > 0:
        plateau = torch.optim.lr_scheduler.ReduceLROnPlateau(
            opt, factor=cfg.lr_plateau, patience=4, threshold=MIN_REL_IMPROVEMENT
        )
    gen = torch.Generator().manual_seed(cfg.seed)
    # A fixed random subset for the BatchNorm statistics: evaluations differ only by weights.
    bn_inputs = train_t[0][torch.randperm(n, generator=gen)[:BN_SAMPLES].to(device)]
    drop_last = n > cfg.batch_size  # BatchNorm needs > 1 sample per batch
    metric_key = "flow_rmse_rad_s" if cfg.task == "flow" else "accuracy"
    history: list[dict[str, float]] = []
    best = math.inf
    best_epoch = 0
    best_state = {k: v.clone() for k, v in model.state_dict().items()}
    start = time.monotonic()
    stopped = "epochs"
    bar = tqdm(range(1, cfg.epochs + 1), desc=cfg.name, unit="epoch", disable=not cfg.progress)
    for epoch in bar:
        model.train()
        order = torch.randperm(n, generator=gen).to(device)
        total, count = 0.0, 0
        for i in range(0, n, cfg.batch_size):
            idx = order[i : i + cfg.batch_size]
            if drop_last and idx.numel() < cfg.batch_size:
                break
            batch = tuple(t[idx].clone() for t in train_t)
            if cfg.augment:
                task.augment(batch, gen)
            if cfg.mirror and isinstance(task, _Collision):
                task.mirror(batch, gen)
            opt.zero_grad()
            loss = task.loss(model(batch[0]), batch)
            loss.backward()
            opt.step()
            total += loss.item() * idx.numel()
            count += idx.numel()
        _recalibrate_bn(model, bn_inputs, cfg.batch_size)
        val = task.metrics(_predict(model, val_t[0]), val_t)
        row = {"epoch": float(epoch), "train_loss": total / max(count, 1)}
        row.update({f"val_{k}": v for k, v in val.items()})
        history.append(row)
        score = task.select(val)
        if plateau is not None:
            plateau.step(score)
        row["lr"] = opt.param_groups[0]["lr"]
        if score < best * (1.0 - MIN_REL_IMPROVEMENT):
            best, best_epoch = score, epoch
            best_state = {k: v.clone() for k, v in model.state_dict().items()}
        bar.set_postfix(loss=f"{row['train_loss']:.4f}", val=f"{val[metric_key]:.4f}",
                        best=best_epoch)
        if epoch - best_epoch >= cfg.patience:
            stopped = f"early stop: no improvement for {cfg.patience} epochs"
            break
        if time.monotonic() - start > cfg.time_budget_s:
            stopped = f"time budget {cfg.time_budget_s:g} s spent"
            break
    bar.close()

    model.load_state_dict(best_state)
    model.eval()
    val_best = task.metrics(_predict(model, val_t[0]), val_t)
    test = task.metrics(_predict(model, test_t[0]), test_t) if test_t[0].shape[0] else {}
    model.to("cpu")
    best_state = {k: v.cpu() for k, v in best_state.items()}
    torch.save(best_state, run_dir / "model.pt")
    onnx_path = export_onnx(
        model, cfg.task, task.input_shape, run_dir / "model.onnx",
        {"profile": cfg.profile, "arch": cfg.arch, "seed": str(cfg.seed),
         "data_seed": str(task.meta.get("seed", "")), "run": run_dir.name},
    )
    _plot_curves(history, metric_key, run_dir / "curves.png")
    metrics = {
        "name": cfg.name, "best_epoch": best_epoch, "epochs_run": len(history),
        "stopped": stopped, "train_seconds": time.monotonic() - start, "device": str(device),
        "counts": {s: int(t[0].shape[0]) for s, t in zip(SPLITS, (train_t, val_t, test_t),
                                                         strict=True)},
        "val": val_best, "test": test, "data_meta": task.meta, "history": history,
    }
    (run_dir / "metrics.json").write_text(json.dumps(metrics, indent=2, default=str))
    return TrainResult(run_dir, onnx_path, best_epoch, val_best[metric_key], test, history,
                       stopped)

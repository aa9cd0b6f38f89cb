"""Shipping a trained run: copy its ONNX file to ``models/`` and write the model card.

``models/flow_<profile>.onnx`` / ``models/collision.onnx`` with ``models/<name>.md`` beside:
profile, architecture, input, parameter count, data root and seed, split sizes, validation
and test metrics, the run folder and the command that reproduces it. Needs no torch.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path
from typing import Any

from onboard_agent.errors import UserError
from onboard_agent.paths import MODELS, model_file


def _fmt(metrics: dict[str, Any]) -> list[str]:
    return [f"| {k} | {v:.4f} |" if isinstance(v, float) else f"| {k} | {v} |"
            for k, v in metrics.items()]


def _make_line(profile: str, root: str, kind: str, meta: dict[str, Any]) -> list[str]:
    """The ``dataset make`` line of one generated dataset; none for a collision dataset whose
    meta.json predates the frame counts."""
    if kind == "flow":
        counts = meta.get("counts") or {}
        sizes = " ".join(f"--flow-{k} {counts[k]}" for k in ("train", "val", "test")
                         if k in counts)
    elif "frames" in meta:
        frames = meta["frames"]
        sizes = (f"--collision-frames {frames['train_val']} "
                 f"--collision-test-frames {frames['test']}")
    else:
        return []
    physics = meta.get("physics", "nominal")
    wide = f" --physics {physics}" if physics != "nominal" else ""
    return [f"    batmobility dataset make --profile {profile} --root {root} "
            f"--kind {kind} --seed {meta.get('seed', 0)} {sizes}{wide}"]


def _dataset_command(cfg: dict[str, Any], met: dict[str, Any]) -> list[str]:
    """The commands that regenerate a run's data: ``dataset make`` (split sizes, seed), one per
    source plus the ``dataset merge`` line for a merged dataset."""
    meta = dict(met.get("data_meta", {}))
    kind, profile = cfg["task"], cfg["profile"]
    sources = meta.get("merged_from")
    if not sources:
        meta.setdefault("counts", met.get("counts"))
        return _make_line(profile, cfg["data_root"], kind, meta)
    lines = [line for m in sources for line in _make_line(profile, m["root"], kind, m)]
    roots = " ".join(m["root"] for m in sources)
    return [*lines, f"    batmobility dataset merge {roots} --out {cfg['data_root']} "
                    f"--profile {profile} --kind {kind}"]


def model_card(run_dir: Path, name: str, params: int | None = None,
               evaluation: list[str] | None = None) -> str:
    """Markdown card for the run in ``run_dir`` (reads config.json and metrics.json), with
    ``evaluation`` (markdown lines, e.g. the per-class test table) appended."""
    try:
        cfg = json.loads((run_dir / "config.json").read_text())
        met = json.loads((run_dir / "metrics.json").read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise UserError(f"{run_dir}: not a complete training run ({exc})") from None
    meta = met.get("data_meta", {})
    aug = "--augment" if cfg.get("augment") else "--no-augment"
    flag = (f"--profile {cfg['profile']} --loss {cfg['loss']} {aug}" if cfg["task"] == "flow"
            else f"--collision --collision-data {cfg['profile']} {aug}"
            + (" --mirror" if cfg.get("mirror") else ""))
    wd = cfg.get("weight_decay", 0.0)
    optimiser = f"AdamW weight decay {wd:g}" if wd else "Adam"
    flow = cfg["task"] == "flow"
    loss = cfg["loss"] if flow else "cross-entropy"
    held_out = "held-out surfaces" if flow else "held-out scenes"
    lines = [
        f"# Model card: {name}",
        "",
        f"- task: {cfg['task']}; profile: {cfg['profile']}; architecture: {cfg['arch']}",
        f"- trained: run `{run_dir.name}` (named <model>-<UTC start time>), "
        f"{met['train_seconds']:.0f} s",
        f"- parameters: {params if params is not None else 'see `batmobility train --dry-run`'}",
        f"- data: `{cfg['data_root']}`, generator seed {meta.get('seed', '?')}, "
        f"generator {meta.get('generator', meta.get('generator_version', '?'))}",
        f"- split sizes: {met.get('counts')}",
        f"- recipe: {optimiser} lr {cfg['lr']:g}, batch {cfg['batch_size']}, loss {loss}, "
        f"seed {cfg['seed']}, best epoch {met['best_epoch']} of {met['epochs_run']} "
        f"({met['stopped']})",
        "",
        "## Validation", "", "| metric | value |", "|---|---|", *_fmt(met["val"]), "",
        f"## Test ({held_out})", "", "| metric | value |", "|---|---|",
        *_fmt(met["test"]), "",
        *([f"## Test per group ({held_out})", "", *evaluation, ""] if evaluation else []),
        "## Reproduce", "",
        *_dataset_command(cfg, met),
        f"    batmobility train {flag} --data {cfg['data_root']} --seed {cfg['seed']} "
        f"--lr {cfg['lr']:g} --lr-plateau {cfg.get('lr_plateau', 0):g} "
        + (f"--weight-decay {wd:g} " if wd else "")
        + f"--batch-size {cfg['batch_size']} --epochs {cfg['epochs']} "
        f"--patience {cfg['patience']} --time-budget {cfg['time_budget_s']:g} --ship",
        "",
    ]
    return "\n".join(lines)


def ship(run_dir: Path, name: str, params: int | None = None, models: Path = MODELS,
         evaluation: list[str] | None = None) -> Path:
    """Copy ``run_dir/model.onnx`` to ``models/<name>.onnx`` and write ``<name>.md``."""
    src = run_dir / "model.onnx"
    if not src.exists():
        raise UserError(f"{src}: run has no exported model")
    models.mkdir(parents=True, exist_ok=True)
    dst = model_file(name, models)
    card = model_card(run_dir, name, params, evaluation)
    shutil.copyfile(src, dst)
    (models / f"{name}.md").write_text(card)
    return dst

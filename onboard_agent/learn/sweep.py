"""The paper's ablation (Table 2): preprocessing parameters x architectures on the 15 Hz setup.

Each grid row is a variant of the ``15hz`` profile with other T_int, theta_res, theta_max, K
and M x N. :func:`write_variants` writes one profile TOML per row (``<root>/sweep/profiles/``)
so that the simulator's ``batmobility dataset make --profile <toml>`` can make its dataset
(``<root>/flow_<variant>/``); :func:`run_sweep` trains ResNet18 and ResNet18Mini on every
variant that has data and writes ``sweep.md`` with the validation flow RMSE (rad/s) beside
the paper's numbers. The paper's 90 degree rows use 4 degree steps, which do not divide 90; the
variants use 88 degrees (22 steps), the nearest grid that ends on a whole step.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import tomli_w

from onboard_agent.jobs import JobRunner, PoolRunner, collect
from onboard_agent.learn.data import flow_dir
from onboard_agent.radar.profile import load_profile, profile_from_dict

SWEEP_ARCHS: tuple[str, ...] = ("resnet18", "mini")


@dataclass(frozen=True)
class GridRow:
    """One Table 2 row; ``paper`` = the paper's validation RMSE (rad/s) per architecture."""

    t_int_ms: float
    theta_res_deg: float
    theta_max_deg: float
    k: int
    m: int
    n: int
    paper: tuple[float, float]

    @property
    def name(self) -> str:
        return (f"sweep-{self.t_int_ms:g}ms-{self.theta_res_deg:g}x{self.theta_max_deg:g}"
                f"-k{self.k}-{self.m}x{self.n}")


TABLE2: tuple[GridRow, ...] = (
    GridRow(70, 4, 88, 3, 32, 32, (0.071, 0.076)),
    GridRow(140, 4, 88, 3, 32, 32, (0.069, 0.071)),
    GridRow(140, 6, 60, 3, 32, 32, (0.071, 0.072)),
    GridRow(140, 6, 60, 4, 32, 32, (0.069, 0.073)),
    GridRow(140, 6, 60, 4, 24, 24, (0.071, 0.074)),
)


def variant_dict(row: GridRow, base: str = "15hz") -> dict[str, Any]:
    """The base profile's TOML data with the row's preprocessing (validated)."""
    data = load_profile(base).to_toml_dict()
    data["name"] = row.name
    data["description"] = f"Table 2 sweep variant of {base}"
    data["model"] = "mini"
    data["flow"].update(integration_time_ms=row.t_int_ms, theta_res_deg=row.theta_res_deg,
                        theta_max_deg=row.theta_max_deg, range_subsample=row.k,
                        heatmap_rows=row.m, heatmap_cols=row.n)
    profile_from_dict(data, row.name)
    return data


def write_variants(root: Path, rows: tuple[GridRow, ...] = TABLE2) -> list[Path]:
    """Write one profile TOML per row under ``<root>/sweep/profiles``; returns the paths."""
    folder = Path(root) / "sweep" / "profiles"
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for row in rows:
        path = folder / f"{row.name}.toml"
        path.write_text(tomli_w.dumps(variant_dict(row)))
        paths.append(path)
    return paths


def sweep_cell(cfg: Any) -> float:
    """Train one grid cell (a ``TrainConfig``); its validation flow RMSE (rad/s)."""
    from onboard_agent.learn.train import train

    res = train(cfg)
    return float(json.loads((res.run_dir / "metrics.json").read_text())["val"]
                 ["flow_rmse_rad_s"])


def run_sweep(root: Path, out: Path, overrides: dict[str, Any],
              rows: tuple[GridRow, ...] = TABLE2, runner: JobRunner | None = None
              ) -> tuple[Path, list[str]]:
    """Train every (row, architecture) with data, one job per cell on ``runner`` (default:
    one local process, one cell after another); write ``out/sweep.md`` and ``.json``.

    Returns the markdown path and the variants that still need a dataset.
    """
    from onboard_agent.learn.train import TrainConfig

    out.mkdir(parents=True, exist_ok=True)
    missing = [row.name for row in rows if not flow_dir(root, row.name).exists()]
    cells: list[tuple[str, str]] = [(row.name, arch) for row in rows
                                    if row.name not in missing for arch in SWEEP_ARCHS]
    cfgs = [(TrainConfig(**{"progress": False, **overrides, "task": "flow", "profile": name,
                            "arch": arch, "data_root": root, "runs_root": out / "runs"}),)
            for name, arch in cells]
    threads = int(overrides.get("threads", 1))
    run = runner or PoolRunner(1)
    gpus = 1.0 if overrides.get("device", "cpu") != "cpu" and run.gpus >= 1 else 0.0
    rmse = collect(run, "sweep", sweep_cell, cfgs, cpus=threads, gpus=gpus)
    results: dict[str, dict[str, float]] = {}
    for (name, arch), value in zip(cells, rmse, strict=True):
        results.setdefault(name, {})[arch] = value
    lines = ["# Flow ablation (paper Table 2), validation flow RMSE (rad/s)", "",
             "| T_int | theta_res | theta_max | K | M, N | ResNet18 | Mini | paper ResNet18 "
             "| paper Mini |", "|---|---|---|---|---|---|---|---|---|"]
    for row in rows:
        got = results.get(row.name, {})
        shown = [f"{got[a]:.3f}" if a in got else "no data" for a in SWEEP_ARCHS]
        lines.append(f"| {row.t_int_ms:g} ms | {row.theta_res_deg:g} | {row.theta_max_deg:g} "
                     f"| {row.k} | {row.m}, {row.n} | {shown[0]} | {shown[1]} "
                     f"| {row.paper[0]:.3f} | {row.paper[1]:.3f} |")
    md = out / "sweep.md"
    md.write_text("\n".join(lines) + "\n")
    (out / "sweep.json").write_text(json.dumps(results, indent=2))
    return md, missing

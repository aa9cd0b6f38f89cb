"""Reading the simulator's datasets (the dataset contract of the simulator issue).

Layout under a root folder (default ``data/``)::

    flow_<profile>/{train,val,test}.npz   heatmaps (n,2,M,N) float32 in [0, 1], velocity (n,2)
                                          m/s array frame, altitude (n,) true height m,
                                          altitude_radar (n,) DSP estimate m (<= 0: invalid),
                                          flow (n,2) rad/s,
                                          surface (n,) str, surface_class (n,) str
    flow_<profile>/meta.json              profile, seed, counts, surfaces per split, generator
    collision_<profile>/{train,val,test}.npz  crops (n,1,R,A) float32 in [0, 1], label (n,)
                                          int64 (1 = obstacle within 1 m), sector (n,) str,
                                          material (n,) str, distance (n,) float32 m to
                                          the nearest obstacle in the sector (inf: none
                                          within 6 m; optional, NaN when absent)
    collision_<profile>/meta.json

Every array is checked on load; a malformed file is a :class:`UserError` naming the file, the
array, what was found and what was expected.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numpy as np

from onboard_agent.errors import UserError

SPLITS: tuple[str, ...] = ("train", "val", "test")
SURFACE_CLASSES: tuple[str, ...] = ("rough", "moderate", "smooth")
DEFAULT_ROOT = Path("data")


@dataclass(frozen=True)
class FlowSplit:
    """One split of a flow dataset; see the module docstring for units and frames."""

    heatmaps: np.ndarray
    velocity: np.ndarray
    altitude: np.ndarray
    altitude_radar: np.ndarray
    flow: np.ndarray
    surface: np.ndarray
    surface_class: np.ndarray

    def __len__(self) -> int:
        return int(self.heatmaps.shape[0])

    @property
    def heatmap_shape(self) -> tuple[int, int, int]:
        c, m, n = self.heatmaps.shape[1:]
        return (int(c), int(m), int(n))

    @property
    def altitude_valid(self) -> np.ndarray:
        """(n,) bool: the DSP altitude is valid (the generator writes -1 when it is not)."""
        return self.altitude_radar > 0

    def subset(self, mask: np.ndarray) -> FlowSplit:
        """The samples where ``mask`` (n,) is true."""
        return FlowSplit(*(getattr(self, f.name)[mask] for f in fields(self)))


@dataclass(frozen=True)
class CollisionSplit:
    """One split of a collision dataset; see the module docstring."""

    crops: np.ndarray
    label: np.ndarray
    sector: np.ndarray
    material: np.ndarray
    distance: np.ndarray

    def __len__(self) -> int:
        return int(self.crops.shape[0])

    @property
    def crop_shape(self) -> tuple[int, int, int]:
        c, r, a = self.crops.shape[1:]
        return (int(c), int(r), int(a))


def flow_dir(root: Path, profile: str) -> Path:
    return Path(root) / f"flow_{profile}"


def collision_dir(root: Path, profile: str) -> Path:
    return Path(root) / f"collision_{profile}"


def read_meta(folder: Path) -> dict[str, Any]:
    """The dataset's ``meta.json`` (an empty dict when the generator wrote none)."""
    path = folder / "meta.json"
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text())
    except json.JSONDecodeError as exc:
        raise UserError(f"{path}: not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise UserError(f"{path}: expected a JSON object, got {type(data).__name__}")
    return data


def _open(path: Path) -> dict[str, np.ndarray]:
    if not path.exists():
        raise UserError(
            f"{path}: dataset split not found; generate it first with `batmobility dataset`"
        )
    try:
        with np.load(path, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (OSError, ValueError) as exc:
        raise UserError(f"{path}: not a readable .npz file ({exc})") from None


def _take(
    arrays: dict[str, np.ndarray], path: Path, name: str, ndim: int, n: int | None
) -> np.ndarray:
    if name not in arrays:
        raise UserError(f"{path}: array {name!r} missing (has {', '.join(sorted(arrays))})")
    a = arrays[name]
    if a.ndim != ndim:
        raise UserError(f"{path}: array {name!r} has {a.ndim} dimensions {a.shape}, need {ndim}")
    if n is not None and a.shape[0] != n:
        raise UserError(f"{path}: array {name!r} has {a.shape[0]} rows, the split has {n}")
    return a


def _float(a: np.ndarray, path: Path, name: str, lo: float | None = None,
           hi: float | None = None) -> np.ndarray:
    out = np.asarray(a, dtype=np.float32)
    if not np.all(np.isfinite(out)):
        raise UserError(f"{path}: array {name!r} holds NaN or infinite values")
    if lo is not None and out.size and float(out.min()) < lo:
        raise UserError(f"{path}: array {name!r} minimum {float(out.min()):g} is below {lo:g}")
    if hi is not None and out.size and float(out.max()) > hi:
        raise UserError(f"{path}: array {name!r} maximum {float(out.max()):g} exceeds {hi:g}")
    return out


def load_flow_split(root: Path, profile: str, split: str) -> FlowSplit:
    """Load and check ``<root>/flow_<profile>/<split>.npz``."""
    if split not in SPLITS:
        raise UserError(f"split {split!r}: must be one of {', '.join(SPLITS)}")
    path = flow_dir(root, profile) / f"{split}.npz"
    z = _open(path)
    hm = _take(z, path, "heatmaps", 4, None)
    n = hm.shape[0]
    if hm.shape[1] != 2:
        raise UserError(f"{path}: heatmaps have {hm.shape[1]} channels, need 2 (X, Y)")
    surface_class = _take(z, path, "surface_class", 1, n).astype(str)
    bad = sorted(set(surface_class.tolist()) - set(SURFACE_CLASSES))
    if bad:
        raise UserError(
            f"{path}: surface_class {bad[0]!r} is not one of {', '.join(SURFACE_CLASSES)}"
        )
    velocity = _float(_take(z, path, "velocity", 2, n), path, "velocity")
    flow = _float(_take(z, path, "flow", 2, n), path, "flow")
    if velocity.shape[1] != 2 or flow.shape[1] != 2:
        raise UserError(f"{path}: velocity and flow need 2 columns (x, y)")
    return FlowSplit(
        heatmaps=_float(hm, path, "heatmaps", 0.0, 1.0),
        velocity=velocity,
        altitude=_float(_take(z, path, "altitude", 1, n), path, "altitude", 0.0),
        altitude_radar=_float(_take(z, path, "altitude_radar", 1, n), path, "altitude_radar"),
        flow=flow,
        surface=_take(z, path, "surface", 1, n).astype(str),
        surface_class=surface_class,
    )


def load_collision_split(root: Path, profile: str, split: str) -> CollisionSplit:
    """Load and check ``<root>/collision_<profile>/<split>.npz``."""
    if split not in SPLITS:
        raise UserError(f"split {split!r}: must be one of {', '.join(SPLITS)}")
    path = collision_dir(root, profile) / f"{split}.npz"
    z = _open(path)
    crops = _take(z, path, "crops", 4, None)
    n = crops.shape[0]
    if crops.shape[1] != 1:
        raise UserError(f"{path}: crops have {crops.shape[1]} channels, need 1")
    label = _take(z, path, "label", 1, n)
    if not np.issubdtype(label.dtype, np.integer):
        raise UserError(f"{path}: label has dtype {label.dtype}, need an integer type")
    if label.size and not set(np.unique(label).tolist()) <= {0, 1}:
        raise UserError(f"{path}: label holds values other than 0 and 1")
    return CollisionSplit(
        crops=_float(crops, path, "crops", 0.0, 1.0),
        label=label.astype(np.int64),
        sector=_take(z, path, "sector", 1, n).astype(str),
        material=_take(z, path, "material", 1, n).astype(str),
        distance=(_take(z, path, "distance", 1, n).astype(np.float32) if "distance" in z
                  else np.full(n, np.nan, np.float32)),
    )

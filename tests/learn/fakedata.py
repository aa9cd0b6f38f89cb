"""A tiny physics-based stand-in for the simulator's datasets, for the learning tests only.

Heatmaps come from a point-scatterer ground seen by the two 4-element lambda/2 sub-arrays: the
slow-time signal of each scatterer advances by 4 pi v_r T_loop / lambda per loop with
``v_r = -(vx ux + vy uy) + vz cos(theta)`` (docs/simulator.md, Physics model), then the
artifact's chain:
mean removal over chirps, doppler FFT, fftshift, Bartlett beams on the profile's angle grid,
ln power, a fixed window to [0, 1] and an area resize to M x N. Surface classes differ in the
backscatter pattern (Lambert for rough, geometric optics with small rms slope for smooth).
The files follow the dataset contract exactly.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from onboard_agent.dsp.geometry import angle_grid_deg
from onboard_agent.dsp.resize import area_weights
from onboard_agent.radar.profile import Profile

SURFACES = {"carpet": "rough", "concrete": "rough", "wood": "moderate", "whiteboard": "smooth"}
RMS_SLOPE = {"rough": None, "moderate": 0.35, "smooth": 0.12}


def render_heatmap(
    profile: Profile,
    velocity: tuple[float, float],
    surface_class: str,
    rng: np.random.Generator,
    v_z: float = 0.0,
    scatterers: int = 300,
    snr_db: float = 25.0,
) -> np.ndarray:
    """One float32 (2, M, N) heatmap in [0, 1] for radar ground velocity ``velocity`` (m/s)."""
    nd = profile.fifo_loops
    t_loop = profile.down.loop_time_us * 1e-6
    lam = profile.down.wavelength_m
    u_max = np.sin(np.deg2rad(70.0))
    r = u_max * np.sqrt(rng.uniform(0, 1, scatterers))
    phi = rng.uniform(0, 2 * np.pi, scatterers)
    ux, uy = r * np.cos(phi), r * np.sin(phi)
    cos_t = np.sqrt(1.0 - ux**2 - uy**2)
    slope = RMS_SLOPE[surface_class]
    if slope is None:
        sigma0 = cos_t**2
    else:
        tan2 = (1.0 - cos_t**2) / cos_t**2
        sigma0 = np.exp(-tan2 / (2 * slope**2)) / cos_t**4
    amp = np.sqrt(sigma0 / sigma0.sum()) * rng.rayleigh(1.0, scatterers)
    v_r = -(velocity[0] * ux + velocity[1] * uy) + v_z * cos_t
    loops = np.arange(nd)
    slow = np.exp(1j * (4 * np.pi / lam * t_loop * np.outer(loops, v_r)))  # (nd, S)
    grid = np.deg2rad(angle_grid_deg(profile.flow.theta_max_deg, profile.flow.theta_res_deg))
    steer = np.exp(-1j * np.pi * np.outer(np.arange(4), np.sin(grid)))  # (4, n_ang)
    noise_sigma = 10 ** (-snr_db / 20)
    lo, hi = profile.flow.log_power_range
    span = hi - lo
    rows, cols = profile.flow.heatmap_rows, profile.flow.heatmap_cols
    resize_r, resize_c = area_weights(nd, rows), area_weights(grid.size, cols)
    out = np.empty((2, rows, cols), dtype=np.float32)
    for ch, u in enumerate((ux, uy)):
        element = np.exp(-1j * np.pi * np.outer(np.arange(4), u))  # (4, S)
        phase0 = np.exp(1j * rng.uniform(0, 2 * np.pi, scatterers))
        x = slow @ (amp * phase0 * element).T  # (nd, 4)
        x = x + noise_sigma * (rng.standard_normal(x.shape) + 1j * rng.standard_normal(x.shape))
        x = x - x.mean(axis=0)
        d = np.fft.fftshift(np.fft.fft(x, axis=0), axes=0)
        p = np.abs(d @ steer.conj()) ** 2  # (nd, n_ang)
        floor = np.log(nd * 4 * 2 * noise_sigma**2)
        h = np.clip((np.log(p + 1e-30) - floor + 2.0) / span, 0.0, 1.0)
        out[ch] = resize_r @ h @ resize_c.T
    return out


def make_flow_split(
    profile: Profile, n: int, seed: int, surfaces: list[str] | None = None
) -> dict[str, Any]:
    """Arrays of one flow split in the contract's layout."""
    rng = np.random.default_rng(seed)
    names = surfaces or list(SURFACES)
    v_lim = 0.8 * profile.down.v_max_m_s
    hm = np.empty((n, *profile.heatmap_shape), dtype=np.float32)
    vel = rng.uniform(-v_lim, v_lim, (n, 2)).astype(np.float32)
    alt = rng.uniform(0.4, 3.0, n).astype(np.float32)
    surface = np.array([names[i % len(names)] for i in range(n)])
    klass = np.array([SURFACES[s] for s in surface])
    for i in range(n):
        hm[i] = render_heatmap(profile, (float(vel[i, 0]), float(vel[i, 1])), klass[i], rng)
    alt_radar = (alt + rng.normal(0, 0.03, n)).astype(np.float32)
    return {
        "heatmaps": hm,
        "velocity": vel,
        "altitude": alt,
        "altitude_radar": alt_radar,
        "flow": (vel / alt[:, None]).astype(np.float32),
        "surface": surface,
        "surface_class": klass,
    }


def make_collision_split(
    n: int, seed: int, shape: tuple[int, int] = (32, 30)
) -> dict[str, Any]:
    """Sector crops (n, 1, R, A): obstacle = a bright blob at a near range bin (label 1)."""
    rng = np.random.default_rng(seed)
    r_bins, a_bins = shape
    label = (np.arange(n) % 2).astype(np.int64)
    crops = rng.uniform(0.0, 0.3, (n, 1, r_bins, a_bins)).astype(np.float32)
    near = int(r_bins / 3)
    for i in np.flatnonzero(label):
        rr = rng.integers(1, near)
        aa = rng.integers(2, a_bins - 2)
        crops[i, 0, rr - 1 : rr + 2, aa - 2 : aa + 3] += 0.6
    for i in np.flatnonzero(label == 0):  # far clutter only
        rr = rng.integers(near + 3, r_bins - 1)
        crops[i, 0, rr, rng.integers(0, a_bins)] += 0.6
    materials = np.array(["wall", "glass", "metal"])[np.arange(n) % 3]
    sectors = np.array(["left", "center", "right"])[rng.integers(0, 3, n)]
    distance = np.where(label == 1, rng.uniform(0.3, 1.0, n), rng.uniform(1.05, 8.0, n))
    distance[distance > 6.0] = np.inf  # nothing in the sector
    return {"crops": np.clip(crops, 0, 1), "label": label, "sector": sectors,
            "material": materials, "distance": distance.astype(np.float32)}


def write_flow_dataset(root: Path, profile: Profile, sizes: dict[str, int], seed: int) -> Path:
    """Write ``<root>/flow_<profile>/{train,val,test}.npz`` + meta.json; held-out surfaces."""
    folder = root / f"flow_{profile.name}"
    folder.mkdir(parents=True, exist_ok=True)
    surfaces = {"train": ["carpet", "wood", "whiteboard"], "val": ["concrete", "whiteboard"],
                "test": ["concrete", "wood", "whiteboard"]}
    for k, (split, n) in enumerate(sizes.items()):
        np.savez(folder / f"{split}.npz", **make_flow_split(profile, n, seed + k, surfaces[split]))
    meta = {"profile": profile.name, "seed": seed, "counts": sizes, "surfaces": surfaces,
            "generator": "tests/learn/fakedata"}
    (folder / "meta.json").write_text(json.dumps(meta))
    return folder


def write_collision_dataset(root: Path, profile: str, sizes: dict[str, int], seed: int) -> Path:
    folder = root / f"collision_{profile}"
    folder.mkdir(parents=True, exist_ok=True)
    for k, (split, n) in enumerate(sizes.items()):
        np.savez(folder / f"{split}.npz", **make_collision_split(n, seed + k))
    frames = {"train_val": (sizes["train"] + sizes["val"]) // 3, "test": sizes["test"] // 3}
    (folder / "meta.json").write_text(json.dumps({"profile": profile, "seed": seed,
                                                  "counts": sizes, "frames": frames}))
    return folder

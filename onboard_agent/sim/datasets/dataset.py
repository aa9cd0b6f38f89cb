"""Training datasets from the simulator, through the project's own decoder and DSP.

Every sample goes the hardware way: scene -> raw LVDS bytes -> :class:`CubeAssembler` ->
:class:`FlowProcessor` (downward heatmaps + altitude) or :class:`CaponProcessor` (forward
sector crops). Layout (the contract :mod:`onboard_agent.learn.data` reads)::

    <root>/flow_<profile>/{train,val,test}.npz + meta.json
    <root>/collision_<profile>/{train,val,test}.npz + meta.json

Flow: work is cut into jobs; a job is one random scene (surface of the split, clutter,
occlusion, impairments) and one random trajectory (sweep / hover / steps / turns, height
0.3-3 m, speed <= 0.95 v_max) long enough for ``SAMPLES_PER_JOB`` heatmaps after the FIFO
fills. Labels: ``velocity`` = mean radar-frame velocity (col = X, row = Y) over the chirps in
the FIFO; ``altitude`` = mean true height over the newest frame; ``flow`` = velocity /
altitude; ``altitude_radar`` = the DSP estimate (-1 when it is invalid). Splits are by
surface: :data:`FLOW_SPLITS`; train / val sample counts are 60 / 40.

Collision: a job is one forward scene (layout, materials, people, furniture, near or far
main obstacle) and a short hand-held walk; each frame gives three crops (left, center,
right) labelled by :meth:`FrontScene.labels`. Crops are exactly the collision model's input
(:meth:`CaponProcessor.model_input`: the ln-power sector crops mapped to [0, 1] by the DSP's
fixed window, edge-padded to the widest sector). Train / val are an 80 / 20 split of jobs;
test uses separate jobs. Each split is balanced (equal obstacle / free crops).

Merging: :func:`merge_datasets` joins datasets of one kind and profile made with different
seeds (or sizes) split by split into a new root, so a dataset can grow without regenerating
what exists; its meta.json lists the sources' meta under ``merged_from``.

Determinism: job ``j`` of split ``s`` uses ``default_rng([seed, s, j])`` whichever worker runs
it, in a worker with single-threaded BLAS, and the splits are joined in job order, so the
bytes depend neither on the number of workers nor on where they run (a local pool or Ray,
:mod:`onboard_agent.jobs`). Resumable: each job's arrays come back to the driver (through
Ray's object store on Ray), which saves them as a shard under ``<dir>/.parts/`` and appends a
line to ``.parts/manifest.jsonl``; a rerun skips the shards listed there, and a job that
fails is retried.
"""

from __future__ import annotations

import json
import math
import os
import shutil
import zipfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from onboard_agent.dsp.capon import CROP_LOG_RANGE, CaponProcessor, collision_input_shape
from onboard_agent.dsp.flow import FlowProcessor
from onboard_agent.errors import UserError
from onboard_agent.jobs import JobRunner, PoolRunner
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.profile import Profile, load_profile
from onboard_agent.sim.radar import motion, variation
from onboard_agent.sim.radar.adc import sample_impairments
from onboard_agent.sim.radar.fmcw import Pose
from onboard_agent.sim.radar.materials import SURFACES
from onboard_agent.sim.radar.scenes import SECTORS, make_down_scene, make_front_scene
from onboard_agent.sim.radar.simulator import RadarSim

GENERATOR_VERSIONS = {"nominal": "batmobility-sim 1.2", "wide": "batmobility-sim 1.3"}
"""The generator of each physics, written into every manifest and raised when that physics'
bytes change. Wide 1.3 (2026-12-25): the receive gain scales the noise with the signal
(variation.py ``rx_gain_db``)."""
FLOW_SPLITS: dict[str, tuple[str, ...]] = {
    "train": ("carpet", "grass", "wood", "tile", "whiteboard"),
    "val": ("gravel", "concrete", "metal"),
    "test": ("asphalt", "foam", "polished_floor"),
}
SPLIT_IDS = {"train": 0, "val": 1, "test": 2}
SAMPLES_PER_JOB = 8
FRAMES_PER_COLLISION_JOB = 4
MANIFEST = "manifest.jsonl"
"""The shards finished so far, one JSON line each, under ``<dataset>/.parts/``."""
ZIP_TIME = (1980, 1, 1, 0, 0, 0)
"""The timestamp of every member of the .npz files written (the zip format's earliest)."""
JobSpec = tuple[str, str, int, str, int, str]
"""A dataset job: (kind, profile, seed, split, index, physics)."""


@dataclass(frozen=True)
class DatasetSizes:
    """Samples per split. Flow: heatmaps; collision: frames (3 crops each, before
    balancing)."""

    flow_train: int = 2400
    flow_val: int = 1600
    flow_test: int = 800
    collision_frames: int = 2000
    collision_test_frames: int = 500


def flow_job(profile_name: str, seed: int, split: str, job: int, physics: str = "nominal",
             n_ground: int = 2000) -> dict[str, np.ndarray]:
    """One flow job's samples (arrays keyed as in the dataset contract). ``physics`` "wide"
    draws the scene's, the vehicle's and the radar unit's physics from
    :data:`~onboard_agent.sim.radar.variation.DOWN_SPANS` with a stream of its own."""
    prof = load_profile(profile_name)
    down = prof.down
    rng = np.random.default_rng([seed, SPLIT_IDS[split], job])
    surfaces = FLOW_SPLITS[split]
    surface = surfaces[job % len(surfaces)]
    fifo_frames = math.ceil(prof.fifo_loops / down.loops_per_frame)
    n_frames = fifo_frames + SAMPLES_PER_JOB - 1
    seconds = n_frames * down.frame_period_ms * 1e-3 + 0.05
    kind = str(rng.choice(list(motion.MOTIONS)))
    traj = motion.MOTIONS[kind](rng, seconds, 0.95 * down.v_max_m_s)
    p0 = traj.position(np.array([0.0]))[0]
    n = int(n_ground * rng.uniform(0.75, 1.25))
    if physics == "wide":
        prng = np.random.default_rng([seed, SPLIT_IDS[split], job, variation.PHYSICS_STREAM])
        sim = RadarSim(down, variation.wide_down_scene(surface, prng, n, (p0[0], p0[1])),
                       variation.vibrating(traj, prng),
                       variation.wide_impairments(prng, down), rng)
    else:
        scene = make_down_scene(surface, rng, n, center=(p0[0], p0[1]))
        sim = RadarSim(down, scene, traj, sample_impairments(rng, down), rng)
    asm = CubeAssembler(down)
    proc = FlowProcessor(prof)
    out: dict[str, list[Any]] = {k: [] for k in ("heatmaps", "velocity", "altitude",
                                                 "altitude_radar")}
    loop_dt = down.loop_time_us * 1e-6
    for k in range(n_frames):
        res = proc.update(asm.frame_bytes(sim.raw(k), k).cube)
        if res.heatmap is None:
            continue
        # chirp (loop) times of the loops in the FIFO: the newest fifo_loops loops
        t = np.concatenate([sim.frame_t0(i) + np.arange(down.loops_per_frame) * loop_dt
                            for i in range(k - fifo_frames + 1, k + 1)])[-prof.fifo_loops:]
        vel = traj.array_velocity(t).mean(axis=0)
        t_new = sim.frame_t0(k) + np.arange(down.loops_per_frame) * loop_dt
        alt = float(traj.altitude(t_new).mean())
        est = res.altitude.altitude_m if res.altitude.valid else -1.0
        out["heatmaps"].append(res.heatmap)
        out["velocity"].append(vel[:2])
        out["altitude"].append(alt)
        out["altitude_radar"].append(est)
    n = len(out["heatmaps"])
    vel_a = np.asarray(out["velocity"], np.float32).reshape(n, 2)
    alt_a = np.asarray(out["altitude"], np.float32)
    return {
        "heatmaps": np.asarray(out["heatmaps"], np.float32).reshape(n, *prof.heatmap_shape),
        "velocity": vel_a,
        "altitude": alt_a,
        "altitude_radar": np.asarray(out["altitude_radar"], np.float32),
        "flow": (vel_a / alt_a[:, None]).astype(np.float32),
        "surface": np.asarray([surface] * n),
        "surface_class": np.asarray([SURFACES[surface].klass] * n),
    }


def collision_sim(prof: Profile, seed: int, split: str, job: int, severity: float = 1.0,
                  density: float | None = None, physics: str = "nominal") -> RadarSim:
    """The forward radar of collision job ``job``: its random scene, hand-held walk of
    :data:`FRAMES_PER_COLLISION_JOB` frames and radar unit (deterministic per argument).
    ``severity`` scales the unit's channel residuals and ``density`` replaces the scene's
    facet density factor (drawn from 0.7-1.3), for held-out physics; the defaults are the
    datasets'. ``physics`` "wide" draws the scene and the unit from
    :mod:`~onboard_agent.sim.radar.variation` (a stream of its own; the walk is the nominal
    job's)."""
    front = prof.front
    rng = np.random.default_rng([seed, SPLIT_IDS[split] + 10, job])
    seconds = FRAMES_PER_COLLISION_JOB * front.frame_period_ms * 1e-3 + 0.05
    height = float(rng.uniform(0.5, 1.8))
    traj = motion.hand_sweep(rng, seconds, float(rng.uniform(0.05, 1.0)), height,
                             motion.MOUNT_FRONT)
    if physics == "wide":
        prng = np.random.default_rng([seed, SPLIT_IDS[split] + 10, job,
                                      variation.PHYSICS_STREAM])
        return RadarSim(front, variation.wide_front_scene(prng, Pose.of(traj, 0.0)), traj,
                        variation.wide_impairments(prng, front), rng)
    n_scale = float(rng.uniform(0.7, 1.3))
    scene = make_front_scene(rng, Pose.of(traj, 0.0),
                             n_scale=n_scale if density is None else density)
    return RadarSim(front, scene, traj, sample_impairments(rng, front, severity), rng)


def collision_frames(prof: Profile, sim: RadarSim) -> Iterator[tuple[int, np.ndarray]]:
    """The valid frames of a collision job's ``sim`` through the hardware path: (frame index,
    the collision model's batch float32 (3, ranges, W): left, center, right)."""
    asm = CubeAssembler(prof.front)
    proc = CaponProcessor(prof)
    for k in range(FRAMES_PER_COLLISION_JOB):
        res = proc.update(asm.frame_bytes(sim.raw(k), k).cube)
        if res.valid:
            yield k, proc.model_input(res)


def collision_job(profile_name: str, seed: int, split: str, job: int,
                  physics: str = "nominal") -> dict[str, np.ndarray]:
    """One collision job's crops (3 per frame)."""
    prof = load_profile(profile_name)
    sim = collision_sim(prof, seed, split, job, physics=physics)
    crops: list[np.ndarray] = []
    labels: list[int] = []
    sectors: list[str] = []
    mats: list[str] = []
    dists: list[float] = []
    for k, batch in collision_frames(prof, sim):
        truth = sim.truth(k)
        assert truth.labels is not None and truth.materials is not None
        assert truth.distances is not None
        for i, (name, _, _) in enumerate(SECTORS):
            crops.append(batch[i][None])
            labels.append(int(truth.labels[i]))
            sectors.append(name)
            mats.append(truth.materials[i])
            dists.append(float(truth.distances[i]))
    return {
        "crops": np.asarray(crops, np.float32).reshape(len(crops), *collision_input_shape(prof)),
        "label": np.asarray(labels, np.int64),
        "sector": np.asarray(sectors, dtype=str),
        "material": np.asarray(mats, dtype=str),
        "distance": np.asarray(dists, np.float32),
    }


def run_job(kind: str, profile_name: str, seed: int, split: str, job: int,
            physics: str = "nominal") -> dict[str, np.ndarray]:
    """One dataset job's arrays: :func:`flow_job` or :func:`collision_job`."""
    fn = flow_job if kind == "flow" else collision_job
    return fn(profile_name, seed, split, job, physics)


def part_name(job: JobSpec) -> str:
    """The shard file of ``job`` (kind, profile, seed, split, index, physics) under
    ``.parts/``."""
    kind, _, _, split, index, *_ = job
    return f"{kind}_{split}_{index:06d}.npz"


def read_manifest(parts: Path) -> dict[str, dict[str, Any]]:
    """Shard name -> its manifest entry (``job``: the job's arguments, ``samples``) for every
    finished shard of ``parts`` (a line cut short by a crash is ignored, its shard redone)."""
    path = parts / MANIFEST
    out: dict[str, dict[str, Any]] = {}
    if not path.exists():
        return out
    for line in path.read_text().splitlines():
        try:
            entry = json.loads(line)
        except json.JSONDecodeError:
            continue
        if (parts / entry["part"]).exists():
            out[entry["part"]] = entry
    return out


def _run_jobs(jobs: list[JobSpec], parts: Path, runner: JobRunner, desc: str,
              progress: Callable[[str], None]) -> None:
    """Run the jobs whose shard is not in ``parts``' manifest; each result is written to
    its shard (and the manifest) on the driver as it arrives, so a crash loses only the
    jobs in flight. A shard made with other arguments (another seed) is a :class:`UserError`."""
    parts.mkdir(parents=True, exist_ok=True)
    done = read_manifest(parts)
    for j in jobs:
        entry = done.get(part_name(j))
        if entry is not None and tuple(entry["job"]) != j:
            raise UserError(f"{parts}: {entry['part']} was made for job {entry['job']}, not "
                            f"{list(j)}; delete {parts} or use the same arguments")
    todo = [j for j in jobs if part_name(j) not in done]
    with (parts / MANIFEST).open("a") as manifest:

        def keep(i: int, arrays: dict[str, np.ndarray]) -> None:
            job = todo[i]
            _save(parts / part_name(job), arrays)
            manifest.write(json.dumps({"part": part_name(job), "job": list(job),
                                       "samples": _samples(arrays)}) + "\n")
            manifest.flush()
            os.fsync(manifest.fileno())

        stats = runner.run(desc, run_job, todo, keep, _samples, initial=len(jobs) - len(todo))
    for line in stats.summary():
        progress(line)


def _samples(arrays: dict[str, np.ndarray]) -> int:
    return int(next(iter(arrays.values())).shape[0])


def _concat(paths: list[Path]) -> dict[str, np.ndarray]:
    """The arrays of the .npz ``paths`` joined along the sample axis; every file must hold the
    first one's array names and sample shapes (:class:`UserError` naming the file if not)."""
    acc: dict[str, list[np.ndarray]] = {}
    for i, p in enumerate(paths):
        with np.load(p, allow_pickle=False) as z:
            if i and set(z.files) != set(acc):
                raise UserError(f"{p}: arrays {sorted(z.files)}, {paths[0]} has {sorted(acc)}")
            for k in z.files:
                v = z[k]
                if i and v.shape[1:] != acc[k][0].shape[1:]:
                    raise UserError(f"{p}: {k} samples are {v.shape[1:]}, {paths[0]}'s "
                                    f"{acc[k][0].shape[1:]}")
                acc.setdefault(k, []).append(v)
    return {k: np.concatenate(v) for k, v in acc.items()}


def _save(path: Path, arrays: dict[str, np.ndarray]) -> None:
    """``np.savez`` with fixed zip timestamps (the file's bytes depend only on the arrays),
    written to a temporary name and renamed into place."""
    tmp = path.with_name(path.name + ".tmp")
    with zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED) as zf:
        for name, value in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=ZIP_TIME)
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asanyarray(value), allow_pickle=False)
    os.replace(tmp, path)


def merge_datasets(sources: list[Path], out_root: Path, kind: str, profile: str,
                   progress: Callable[[str], None] = print) -> Path:
    """Write ``<out_root>/<kind>_<profile>/`` as the split-by-split union of that folder under
    each of ``sources`` (at least two; one generator per physics; same arrays and sample
    shapes); returns the folder. Balanced sources give a balanced union; splits stay disjoint
    as long as the sources' scenes are (different seeds)."""
    if kind not in ("flow", "collision"):
        raise UserError(f"--kind {kind!r}: must be flow or collision")
    if len(sources) < 2:
        raise UserError(f"merge: needs at least two dataset roots, got {len(sources)}")
    name = f"{kind}_{profile}"
    out = Path(out_root) / name
    dirs = [Path(s) / name for s in sources]
    if out.resolve() in {d.resolve() for d in dirs}:
        raise UserError(f"merge: --out {out_root} is one of the sources")
    metas: list[dict[str, Any]] = []
    for d in dirs:
        try:
            metas.append(json.loads((d / "meta.json").read_text()))
        except (OSError, json.JSONDecodeError) as exc:
            raise UserError(f"{d}: not a finished {kind} dataset ({exc})") from None
    # A source that is itself a merge contributes its own sources, so the list stays flat.
    origins = [o for s, m in zip(sources, metas, strict=True)
               for o in m.get("merged_from", [dict(m, root=str(s))])]
    for physics in sorted({str(o.get("physics", "nominal")) for o in origins}):
        gens = {str(o.get("generator")) for o in origins if o.get("physics", "nominal") == physics}
        if len(gens) > 1:
            raise UserError(f"merge: the {physics} sources come from different generators "
                            f"{sorted(gens)}")
    merged = {split: _concat([d / f"{split}.npz" for d in dirs])
              for split in ("train", "val", "test")}
    out.mkdir(parents=True, exist_ok=True)
    counts = {}
    for split, arrays in merged.items():
        _save(out / f"{split}.npz", arrays)
        counts[split] = int(next(iter(arrays.values())).shape[0])
    meta = {
        "kind": kind, "profile": profile, "seed": [o.get("seed") for o in origins],
        "counts": counts, "generator": " + ".join(sorted({str(o.get("generator"))
                                                          for o in origins})),
        "merged_from": origins,
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=2))
    progress(f"{name}: {counts} from {len(sources)} datasets")
    return out


def make_flow(root: Path, profile: Profile, seed: int, sizes: DatasetSizes, workers: int = 2,
              progress: Callable[[str], None] = print, runner: JobRunner | None = None,
              physics: str = "nominal") -> Path:
    """Write ``<root>/flow_<profile>/`` (resumable); returns the folder. Jobs run on
    ``runner`` (default: a local pool of ``workers`` processes); ``physics``: "nominal" or
    "wide" (:mod:`onboard_agent.sim.radar.variation`)."""
    _check_physics(physics)
    out = Path(root) / f"flow_{profile.name}"
    parts = out / ".parts"
    wanted = {"train": sizes.flow_train, "val": sizes.flow_val, "test": sizes.flow_test}
    jobs: list[JobSpec] = [("flow", profile.name, seed, split, j, physics)
                           for split, n in wanted.items()
                           for j in range(math.ceil(n / SAMPLES_PER_JOB))]
    _run_jobs(jobs, parts, runner or PoolRunner(workers), f"flow {profile.name}", progress)
    counts: dict[str, int] = {}
    for split, n in wanted.items():
        arrays = _concat([parts / part_name(j) for j in jobs if j[3] == split])
        arrays = {k: v[:n] for k, v in arrays.items()}
        _save(out / f"{split}.npz", arrays)
        counts[split] = int(arrays["heatmaps"].shape[0])
    meta = {
        "kind": "flow", "profile": profile.name, "seed": seed, "counts": counts,
        "surfaces": {k: list(v) for k, v in FLOW_SPLITS.items()},
        "surface_classes": {k: SURFACES[k].klass for k in SURFACES},
        "heatmap_shape": list(profile.heatmap_shape), "generator": GENERATOR_VERSIONS[physics],
        "physics": physics,
        "labels": "velocity: mean radar-frame (X=col, Y=row) velocity over the FIFO, m/s; "
                  "altitude: true height over the newest frame, m; altitude_radar: DSP "
                  "estimate, -1 if invalid",
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=2))
    shutil.rmtree(parts)
    progress(f"flow_{profile.name}: {counts}")
    return out


def _check_physics(physics: str) -> None:
    if physics not in variation.PHYSICS:
        raise UserError(f"--physics {physics!r}: must be one of {', '.join(variation.PHYSICS)}")


def _balance(arrays: dict[str, np.ndarray], rng: np.random.Generator) -> dict[str, np.ndarray]:
    lab = arrays["label"]
    pos, neg = np.flatnonzero(lab == 1), np.flatnonzero(lab == 0)
    n = min(len(pos), len(neg))
    keep = np.sort(np.concatenate([rng.permutation(pos)[:n], rng.permutation(neg)[:n]]))
    return {k: v[keep] for k, v in arrays.items()}


def make_collision(root: Path, profile: Profile, seed: int, sizes: DatasetSizes,
                   workers: int = 2, progress: Callable[[str], None] = print,
                   runner: JobRunner | None = None, physics: str = "nominal") -> Path:
    """Write ``<root>/collision_<profile>/`` (resumable); returns the folder. Jobs run on
    ``runner`` (default: a local pool of ``workers`` processes); ``physics`` as
    :func:`make_flow`'s."""
    _check_physics(physics)
    out = Path(root) / f"collision_{profile.name}"
    parts = out / ".parts"
    n_jobs = math.ceil(sizes.collision_frames / FRAMES_PER_COLLISION_JOB)
    n_test = math.ceil(sizes.collision_test_frames / FRAMES_PER_COLLISION_JOB)
    jobs: list[JobSpec] = [("collision", profile.name, seed, "train", j, physics)
                           for j in range(n_jobs)]
    jobs += [("collision", profile.name, seed, "test", j, physics) for j in range(n_test)]
    _run_jobs(jobs, parts, runner or PoolRunner(workers), f"collision {profile.name}",
              progress)
    rng = np.random.default_rng([seed, 99])
    train_files = [parts / part_name(j) for j in jobs if j[3] == "train"]
    order = rng.permutation(len(train_files))
    n_val = min(len(train_files) - 1, max(1, round(len(train_files) / 5)))
    groups = {
        "train": [train_files[i] for i in sorted(order[n_val:])],
        "val": [train_files[i] for i in sorted(order[:n_val])],
        "test": [parts / part_name(j) for j in jobs if j[3] == "test"],
    }
    counts: dict[str, int] = {}
    positives: dict[str, float] = {}
    for split, files in groups.items():
        arrays = _balance(_concat(files), rng)
        _save(out / f"{split}.npz", arrays)
        counts[split] = int(arrays["label"].shape[0])
        positives[split] = float(arrays["label"].mean()) if counts[split] else 0.0
    meta = {
        "kind": "collision", "profile": profile.name, "seed": seed, "counts": counts,
        "frames": {"train_val": sizes.collision_frames, "test": sizes.collision_test_frames},
        "positive_fraction": positives, "crop_log_range": list(CROP_LOG_RANGE),
        "sectors": [s[0] for s in SECTORS], "generator": GENERATOR_VERSIONS[physics],
        "physics": physics,
        "split": "train/val 80/20 by scene, test = separate scenes; balanced per split",
        "label": "1 = an obstacle surface within 1 m in the sector (architecture.md 4.2)",
    }
    (out / "meta.json").write_text(json.dumps(meta, indent=2))
    shutil.rmtree(parts)
    progress(f"collision_{profile.name}: {counts}")
    return out

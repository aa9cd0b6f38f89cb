"""``batmobility replay``: the agent's perception pipeline over a recording.

A recording is a capture folder, a ROS bag of RadarFrameFull messages (``FILE.bag`` or a ROS 2
bag folder) or a ``replay://...`` source string with options (``?cfg=...&topic=...``).

The capture is decoded and assembled exactly as in flight (:mod:`onboard_agent.radar`), and
each frame goes through :class:`~onboard_agent.runtime.pipeline.DownwardPipeline` or
:class:`~onboard_agent.runtime.pipeline.ForwardPipeline` -- the same objects the agent runs.
Output: the CSV of architecture.md 4.4, one row per pipeline update (every frame), header first.
Rows without an estimate (FIFO still filling, gappy or bad frames) carry ``nan`` velocities
and quality 0, which is what PX4 receives as "no valid flow".
"""

from __future__ import annotations

import csv
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

import numpy as np
from tqdm import tqdm

from onboard_agent.errors import ConfigError, UserError
from onboard_agent.inference import COLLISION_MODEL, collision_model, flow_model
from onboard_agent.paths import collision_model_file
from onboard_agent.radar.cube import CubeAssembler
from onboard_agent.radar.fromcfg import profile_for_cfg, profile_for_front_cfg
from onboard_agent.radar.profile import (
    Profile,
    available_profiles,
    load_profile,
    shipped_profile,
)
from onboard_agent.radar.source import RadarSource, ReplaySource, is_bag, open_source
from onboard_agent.runtime.pipeline import (
    DownUpdate,
    DownwardPipeline,
    ForwardPipeline,
    FrontUpdate,
    adopt_stream,
    single_threaded_blas,
    stream_mismatch,
)
from onboard_agent.sectors import SECTOR_NAMES

DOWN_COLUMNS = ("frame", "t", "vx", "vy", "flow_x", "flow_y", "altitude", "quality")
FRONT_COLUMNS = ("frame", "t", "p_left", "p_center", "p_right")


@dataclass(frozen=True)
class ReplaySummary:
    role: str
    profile: str
    frames: int
    valid: int
    gappy: int
    health: dict[str, int] = field(default_factory=dict)  # input-health failures by kind


def capture_profile(src: RadarSource, name: str | None) -> Profile:
    """The profile to run: ``name``, else capture.toml's, else the shipped one the cfg
    matches, else a profile made for the cfg and served by the nearest shipped model that
    can (:func:`onboard_agent.radar.fromcfg.profile_for_cfg`).

    The profile's radar for the capture's role is replaced by the capture's own (its
    calibration and range bias); chirp or frame fields that differ are an error.
    """
    role = src.role
    if name is None and src.profile is not None:  # a name, looked up among shipped ones
        if src.profile not in available_profiles():
            raise ConfigError(
                f"capture {src.url}: capture.toml names profile {src.profile!r}, which is not "
                f"shipped ({', '.join(available_profiles())}); pass --profile with its .toml"
            )
        return adopt_stream(shipped_profile(src.profile), role, src.radar)
    ref = name
    if ref is None:
        matches = [p for p in available_profiles()
                   if not stream_mismatch(load_profile(p), role, src.radar)]
        if matches:
            ref = matches[0]
        else:
            serve = profile_for_cfg if role == "down" else profile_for_front_cfg
            try:
                return serve(src.radar, "cfg")
            except ConfigError as exc:
                raise ConfigError(f"capture {src.url}: its radar.cfg matches no shipped "
                                  f"profile and {exc}") from None
    return adopt_stream(load_profile(ref), role, src.radar)


def _fmt(v: float, digits: int = 6) -> str:
    return "nan" if not math.isfinite(v) else f"{v:.{digits}f}"


def open_recording(path: str | Path) -> RadarSource:
    """A capture folder, a ROS bag or a ``replay://`` string (module docstring)."""
    text = str(path)
    if text.startswith("replay://"):
        return open_source(text)
    if is_bag(Path(text)):
        return open_source(f"replay://{text}")
    return ReplaySource(Path(text))


def replay_capture(path: str | Path, out: Path, profile: str | None = None,
                   models_dir: Path | None = None, progress: bool = True) -> ReplaySummary:
    """Run the pipeline over the recording ``path`` and write the CSV to ``out``: complete
    or not at all (written beside it, renamed when done, removed on any error or
    interrupt)."""
    single_threaded_blas()
    with open_recording(path) as src:
        return _replay(src, out, profile, models_dir, progress)


def _replay(src: RadarSource, out: Path, profile: str | None, models_dir: Path | None,
            progress: bool) -> ReplaySummary:
    prof = capture_profile(src, profile)
    part = out.with_name(f".{out.name}.part")  # renamed to ``out`` once complete
    try:
        fh = part.open("w", newline="")
    except OSError as exc:
        raise UserError(f"--out {out}: cannot write: {exc.strerror or exc}") from None
    try:
        with fh:
            summary = _replay_rows(src, prof, fh, models_dir, progress)
        os.replace(part, out)
    finally:
        part.unlink(missing_ok=True)
    return summary


def _replay_rows(src: RadarSource, prof: Profile, fh: TextIO, models_dir: Path | None,
                 progress: bool) -> ReplaySummary:
    role = src.role
    asm = CubeAssembler(src.radar)
    total = src.frame_count()  # for the progress bar
    frames = valid = gappy = 0
    health: dict[str, int] = {}
    w = csv.writer(fh)
    if role == "down":
        mpath = prof.model_file(models_dir) if models_dir else None
        down = DownwardPipeline(prof, flow_model(prof, mpath))
        w.writerow(DOWN_COLUMNS)
    else:
        cpath = collision_model_file(models_dir) if models_dir else COLLISION_MODEL
        front = ForwardPipeline(prof, collision_model(cpath))
        w.writerow(FRONT_COLUMNS)
    bar = tqdm(src.raw_frames(), total=total, unit="frame", disable=not progress,
               desc=f"replay {role} {prof.name}")
    for raw in bar:
        frame = asm.frame(raw)
        frames += 1
        gappy += frame.has_gaps
        u: DownUpdate | FrontUpdate
        if role == "down":
            u = down.process(frame)
            valid += u.valid
            w.writerow([u.frame, _fmt(u.t), _fmt(u.vx), _fmt(u.vy), _fmt(u.flow_x),
                        _fmt(u.flow_y), _fmt(u.altitude, 4), u.quality])
        else:
            u = f = front.process(frame)
            valid += f.valid
            w.writerow([f.frame, _fmt(f.t), _fmt(f.p_left, 4), _fmt(f.p_center, 4),
                        _fmt(f.p_right, 4)])
        if u.health:
            health[u.health] = health.get(u.health, 0) + 1
    return ReplaySummary(role, prof.name, frames, valid, gappy, health)


def _read_csv(path: Path) -> list[dict[str, str]]:
    try:
        with path.open(newline="") as fh:
            return list(csv.DictReader(fh))
    except OSError as exc:
        raise UserError(f"{path}: cannot read: {exc.strerror or exc}") from None


def score_replay(pred_csv: Path, truth_csv: Path) -> dict[str, float]:
    """Score ``batmobility replay`` predictions against a capture's ``truth.csv``.

    Downward: per-axis median and mean absolute angular-flow error (rad/s) and velocity error
    (m/s) over the updates that carry an estimate (quality > 0), plus the fraction of frames
    with one. Forward: per-sector accuracy of ``p >= 0.5`` against the labels.
    """
    pred, truth = _read_csv(pred_csv), _read_csv(truth_csv)
    by_frame = {row["frame"]: row for row in truth}
    if not pred:
        raise UserError(f"{pred_csv}: no predictions")
    if "vx" in pred[0]:
        if "flow_x" not in (truth[0] if truth else {}):
            raise UserError(f"{truth_csv}: not a downward truth file (no flow_x column)")
        errs: list[list[float]] = []
        for row in pred:
            t = by_frame.get(row["frame"])
            if t is None or int(row["quality"]) == 0:
                continue
            errs.append([float(row["flow_x"]) - float(t["flow_x"]),
                         float(row["flow_y"]) - float(t["flow_y"]),
                         float(row["vx"]) - float(t["vx"]), float(row["vy"]) - float(t["vy"])])
        if not errs:
            raise UserError(f"{pred_csv}: no update with quality > 0 to score")
        e = np.abs(np.asarray(errs))
        return {"updates": float(len(pred)), "scored": float(len(errs)),
                "median_flow_x": float(np.median(e[:, 0])),
                "median_flow_y": float(np.median(e[:, 1])),
                "mae_flow_x": float(e[:, 0].mean()), "mae_flow_y": float(e[:, 1].mean()),
                "median_vx": float(np.median(e[:, 2])), "median_vy": float(np.median(e[:, 3]))}
    if "present_left" not in (truth[0] if truth else {}):
        raise UserError(f"{truth_csv}: not a forward truth file (no present_left column)")
    hits: dict[str, list[bool]] = {s: [] for s in SECTOR_NAMES}
    for row in pred:
        t = by_frame.get(row["frame"])
        if t is None or row["p_left"] == "nan":
            continue
        for s in hits:
            hits[s].append((float(row[f"p_{s}"]) >= 0.5) == (t[f"present_{s}"] == "1"))
    out = {"updates": float(len(pred))}
    out.update({f"accuracy_{s}": float(np.mean(h)) if h else math.nan for s, h in hits.items()})
    return out

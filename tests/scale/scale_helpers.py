"""What the Ray tests share: a small seeded dataset of both kinds, and its file hashes; a
small lockstep flight evaluation, and its results.json."""

from __future__ import annotations

import hashlib
from pathlib import Path

from onboard_agent.jobs import JobRunner
from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.datasets.dataset import DatasetSizes, make_collision, make_flow

ROOT = Path(__file__).resolve().parents[2]
PROFILE = load_profile("40hz")
SIZES = DatasetSizes(flow_train=16, flow_val=8, flow_test=8, collision_frames=8,
                     collision_test_frames=4)
"""4 + 1 + 1 flow jobs and 2 + 1 collision jobs: a few seconds each on a quiet core."""
SEED = 5


def dataset_hashes(root: Path) -> dict[str, str]:
    """sha256 of every file of the datasets under ``root`` (shards are gone when done)."""
    files = sorted(p for p in root.rglob("*") if p.is_file())
    assert files, root
    return {str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in files}


def make_both(root: Path, runner: JobRunner) -> list[str]:
    lines: list[str] = []
    make_flow(root, PROFILE, SEED, SIZES, progress=lines.append, runner=runner)
    make_collision(root, PROFILE, SEED, SIZES, progress=lines.append, runner=runner)
    return lines


def workers_of(lines: list[str], stage: str) -> set[str]:
    """The workers a stage's summary names (``  worker <node>:<pid>: ...`` after its line)."""
    out: set[str] = set()
    inside = False
    for line in lines:
        if not line.startswith("  "):
            inside = line.startswith(f"{stage}:")
        elif inside:
            out.add(line.split()[1].rstrip(":"))
    return out




def fly_lockstep(out: Path, runner: JobRunner) -> tuple[str, list[str]]:
    """A lockstep evaluation of three flights (an explore mission with avoidance, a 40 Hz
    loiter, a segment mission of evaluate_profiles), each a job: results.json's text and
    the progress lines."""
    from batmobility.evaluate_flight import evaluate_flight

    lines: list[str] = []
    evaluate_flight(out, ["40hz"], 1, hold_s=5.0, mission_s=5.0, progress=lines.append,
                    segment_seeds=1, floors=("carpet",), switch_run=False, runner=runner)
    return (out / "results.json").read_text(), lines


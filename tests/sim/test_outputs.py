"""Determinism, datasets in the learning contract, the CLI's capture folders and sim://."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from batmobility.cli import app
from onboard_agent.errors import UserError
from onboard_agent.jobs import PoolRunner
from onboard_agent.learn.data import load_collision_split, load_flow_split
from onboard_agent.radar.profile import load_profile
from onboard_agent.sim.datasets import dataset
from onboard_agent.sim.datasets.dataset import DatasetSizes, flow_job, make_collision, make_flow
from onboard_agent.sim.radar.source import open_source

PROFILE = load_profile("40hz")


@pytest.mark.parametrize("url", [
    "sim://carpet?profile=40hz&role=down&seed=7&seconds=1",
    "sim://corridor?profile=40hz&role=front&seed=7&seconds=1",
])
def test_same_seed_same_bytes(url: str) -> None:
    src_a, src_b = open_source(url), open_source(url)
    a = [src_a.frame_bytes(k) for k in range(3)]  # type: ignore[attr-defined]
    b = [src_b.frame_bytes(k) for k in range(3)]  # type: ignore[attr-defined]
    assert a == b
    other = open_source(url.replace("seed=7", "seed=8"))
    assert other.frame_bytes(0) != a[0]  # type: ignore[attr-defined]


def test_flow_job_deterministic_and_labelled() -> None:
    a = flow_job("40hz", 3, "train", 1, n_ground=600)
    b = flow_job("40hz", 3, "train", 1, n_ground=600)
    for k in a:
        assert np.array_equal(a[k], b[k])
    assert a["heatmaps"].shape == (dataset.SAMPLES_PER_JOB, *PROFILE.heatmap_shape)
    assert np.allclose(a["flow"], a["velocity"] / a["altitude"][:, None])
    assert np.all((a["altitude"] >= 0.3) & (a["altitude"] <= 3.0))
    speed = np.hypot(a["velocity"][:, 0], a["velocity"][:, 1])
    assert np.all(speed <= PROFILE.down.v_max_m_s)
    assert set(a["surface"]) <= set(dataset.FLOW_SPLITS["train"])


def test_datasets_follow_the_contract(tmp_path: Path) -> None:
    sizes = DatasetSizes(flow_train=8, flow_val=8, flow_test=8, collision_frames=8,
                         collision_test_frames=4)
    make_flow(tmp_path, PROFILE, 0, sizes, workers=1, progress=lambda _: None)
    make_collision(tmp_path, PROFILE, 0, sizes, workers=1, progress=lambda _: None)
    seen: dict[str, set[str]] = {}
    for split in ("train", "val", "test"):
        f = load_flow_split(tmp_path, "40hz", split)
        assert len(f) == 8 and f.heatmap_shape == PROFILE.heatmap_shape
        seen[split] = set(f.surface.tolist())
        assert seen[split] <= set(dataset.FLOW_SPLITS[split])
        c = load_collision_split(tmp_path, "40hz", split)
        assert c.crops.shape[1] == 1 and set(c.sector.tolist()) <= {"left", "center", "right"}
        assert c.label.sum() * 2 == len(c)  # balanced
        assert ((c.distance <= 1.0) == (c.label == 1)).all()  # the label is the distance
        assert (np.isinf(c.distance) == (c.material == "none")).all()
    assert not seen["train"] & seen["val"] and not seen["test"] & (seen["train"] | seen["val"])
    meta = json.loads((tmp_path / "flow_40hz" / "meta.json").read_text())
    assert meta["counts"] == {"train": 8, "val": 8, "test": 8} and meta["seed"] == 0


def test_merge_joins_two_seeds_split_by_split(tmp_path: Path) -> None:
    sizes = DatasetSizes(8, 8, 8, collision_frames=8, collision_test_frames=4)
    roots = [tmp_path / "s0", tmp_path / "s1"]
    for seed, root in enumerate(roots):
        make_collision(root, PROFILE, seed, sizes, workers=1, progress=lambda _: None)
    out = CliRunner().invoke(app, ["dataset", "merge", *map(str, roots), "--out",
                                   str(tmp_path / "both"), "--kind", "collision"])
    assert out.exit_code == 0, out.output
    for split in ("train", "val", "test"):
        parts = [load_collision_split(r, "40hz", split) for r in roots]
        both = load_collision_split(tmp_path / "both", "40hz", split)
        assert np.array_equal(both.crops, np.concatenate([p.crops for p in parts]))
        assert np.array_equal(both.material, np.concatenate([p.material for p in parts]))
        assert both.label.sum() * 2 == len(both)  # balanced sources, balanced union
    meta = json.loads((tmp_path / "both" / "collision_40hz" / "meta.json").read_text())
    assert meta["seed"] == [0, 1] and [m["root"] for m in meta["merged_from"]] == [
        str(r) for r in roots]
    assert meta["merged_from"][1]["frames"] == {"train_val": 8, "test": 4}
    again = dataset.merge_datasets([tmp_path / "both", roots[0]], tmp_path / "again",
                                   "collision", "40hz", progress=lambda _: None)
    nested = json.loads((again / "meta.json").read_text())  # a merged source stays flat
    assert [m["root"] for m in nested["merged_from"]] == [str(r) for r in (*roots, roots[0])]
    with pytest.raises(UserError, match="is one of the sources"):
        dataset.merge_datasets(roots, roots[0], "collision", "40hz")
    with pytest.raises(UserError, match="at least two"):
        dataset.merge_datasets(roots[:1], tmp_path / "x", "collision", "40hz")
    with pytest.raises(UserError, match="not a finished collision dataset"):
        dataset.merge_datasets([roots[0], tmp_path / "nothing"], tmp_path / "x", "collision",
                               "40hz")
    # one generator per physics: a 1.3 wide set joins a nominal one, never a 1.2 wide one
    metas = [r / "collision_40hz" / "meta.json" for r in roots]
    for path, physics, gen in ((metas[0], "nominal", "batmobility-sim 1.2"),
                               (metas[1], "wide", "batmobility-sim 1.3")):
        path.write_text(json.dumps({**json.loads(path.read_text()), "physics": physics,
                                    "generator": gen}))
    mixed = dataset.merge_datasets(roots, tmp_path / "mixed", "collision", "40hz",
                                   progress=lambda _: None)
    assert json.loads((mixed / "meta.json").read_text())["generator"] == (
        "batmobility-sim 1.2 + batmobility-sim 1.3")
    metas[0].write_text(json.dumps({**json.loads(metas[0].read_text()), "physics": "wide",
                                    "generator": "batmobility-sim 1.2"}))
    with pytest.raises(UserError, match="the wide sources come from different generators"):
        dataset.merge_datasets(roots, tmp_path / "x", "collision", "40hz")
    metas[0].write_text(json.dumps({**json.loads(metas[0].read_text()), "physics": "nominal"}))
    test1 = roots[1] / "collision_40hz" / "test.npz"
    with np.load(test1) as z:
        arrays = {k: z[k] for k in z.files}
    arrays["crops"] = arrays["crops"][..., :-1]
    np.savez(test1, **arrays)
    with pytest.raises(UserError, match=r"crops samples are \(1, 39, 30\)"):
        dataset.merge_datasets(roots, tmp_path / "x", "collision", "40hz")


def test_resume_skips_finished_jobs(tmp_path: Path) -> None:
    jobs = [("flow", "40hz", 0, "train", 0), ("flow", "40hz", 0, "train", 1)]
    parts = tmp_path / "parts"
    runner = PoolRunner(1, show=False)
    dataset._run_jobs(jobs[:1], parts, runner, "t", lambda _: None)
    first = parts / "flow_train_000000.npz"
    stamp = first.stat().st_mtime_ns
    lines: list[str] = []
    dataset._run_jobs(jobs, parts, runner, "t", lines.append)
    assert first.stat().st_mtime_ns == stamp  # kept, not recomputed
    assert (parts / "flow_train_000001.npz").exists()
    assert lines[0].startswith("t: 1 jobs done (1 already on disk), 0 failed, 0 retried")
    assert sorted(dataset.read_manifest(parts)) == ["flow_train_000000.npz",
                                                    "flow_train_000001.npz"]
    other = [("flow", "40hz", 5, "train", 0)]  # another seed must not mix with these shards
    with pytest.raises(UserError, match=r"flow_train_000000\.npz was made for job"):
        dataset._run_jobs(other, parts, runner, "t", lines.append)


def test_cli_sim_writes_a_replayable_capture(tmp_path: Path) -> None:
    out = tmp_path / "cap"
    res = CliRunner().invoke(app, ["sim", "--profile", "40hz", "--radar", "front", "--scene",
                                   "wall", "--seconds", "0.1", "--out", str(out)])
    assert res.exit_code == 0, res.output
    frames = list(open_source(f"replay://{out}").frames())
    assert len(frames) == 4
    assert frames[0].cube.shape == (PROFILE.front.loops_per_frame, 8, PROFILE.front.samples)
    assert np.abs(frames[0].cube).max() > 20


def test_cli_rejects_unknown_scene(tmp_path: Path) -> None:
    res = CliRunner().invoke(app, ["sim", "--radar", "down", "--scene", "wall", "--out",
                                   str(tmp_path / "x")])
    assert res.exit_code != 0
    assert "not a down scene" in str(res.exception) + res.output


def test_cli_dataset_make_parallel_equals_serial(tmp_path: Path) -> None:
    """Two spawned workers give byte-identical splits to one worker (seeded per job)."""
    args = ["dataset", "make", "--profile", "40hz", "--kind", "collision",
            "--collision-frames", "12", "--collision-test-frames", "4", "--seed", "0"]
    for workers, root in (("2", tmp_path / "par"), ("1", tmp_path / "ser")):
        res = CliRunner().invoke(app, [*args, "--workers", workers, "--root", str(root)])
        assert res.exit_code == 0, res.output
    rows = 0
    for split in ("train", "val", "test"):
        a = np.load(tmp_path / "par" / "collision_40hz" / f"{split}.npz")
        b = np.load(tmp_path / "ser" / "collision_40hz" / f"{split}.npz")
        rows += len(a["label"])
        for k in a.files:
            assert np.array_equal(a[k], b[k])
    assert rows > 0

"""Model cards: the reproduce lines regenerate the run's data, merged datasets included."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from onboard_agent.learn.ship import model_card


def test_card_of_a_merged_dataset_regenerates_each_source(collision_run, tmp_path: Path
                                                          ) -> None:
    run = tmp_path / collision_run.run_dir.name
    shutil.copytree(collision_run.run_dir, run)
    met = json.loads((run / "metrics.json").read_text())
    sources = [{"seed": s, "root": f"data/s{s}", "frames": {"train_val": 80 * (s + 1),
                                                            "test": 20}} for s in (0, 1)]
    sources[1]["physics"] = "wide"  # a source made with the wide physics says so
    met["data_meta"] = {"seed": [0, 1], "merged_from": sources}
    (run / "metrics.json").write_text(json.dumps(met))
    cfg = json.loads((run / "config.json").read_text())
    card = model_card(run, "collision")
    assert "generator seed [0, 1]" in card
    lines = card[card.index("## Reproduce"):].splitlines()
    make = [x.strip() for x in lines if "dataset make" in x]
    assert make == [
        "batmobility dataset make --profile 40hz --root data/s0 --kind collision --seed 0 "
        "--collision-frames 80 --collision-test-frames 20",
        "batmobility dataset make --profile 40hz --root data/s1 --kind collision --seed 1 "
        "--collision-frames 160 --collision-test-frames 20 --physics wide",
    ]
    merge = [x.strip() for x in lines if "dataset merge" in x]
    assert merge == [f"batmobility dataset merge data/s0 data/s1 --out {cfg['data_root']} "
                     "--profile 40hz --kind collision"]
    train = next(x for x in lines if "batmobility train" in x)
    assert f"--data {cfg['data_root']}" in train


def test_card_names_mirror_and_weight_decay(collision_run, tmp_path: Path) -> None:
    run = tmp_path / collision_run.run_dir.name
    shutil.copytree(collision_run.run_dir, run)
    cfg = json.loads((run / "config.json").read_text())
    assert "--mirror" not in model_card(run, "collision")
    assert "- recipe: Adam lr" in model_card(run, "collision")
    cfg.update(mirror=True, weight_decay=0.05)
    (run / "config.json").write_text(json.dumps(cfg))
    card = model_card(run, "collision")
    assert "- recipe: AdamW weight decay 0.05 lr" in card
    train = next(x for x in card.splitlines() if "batmobility train --collision" in x)
    assert " --augment --mirror " in train or " --no-augment --mirror " in train
    assert " --weight-decay 0.05 --batch-size " in train

"""Shared fixtures: small fake datasets (contract layout) and one short training run."""

from __future__ import annotations

from pathlib import Path

import pytest
from fakedata import write_collision_dataset, write_flow_dataset

from onboard_agent.radar.profile import Profile, load_profile

PROFILE = "50hz"  # the smallest heatmaps (12 x 24) and network (nano): fast tests


@pytest.fixture(scope="session")
def profile() -> Profile:
    return load_profile(PROFILE)


@pytest.fixture(scope="session")
def data_root(tmp_path_factory: pytest.TempPathFactory, profile: Profile) -> Path:
    root = tmp_path_factory.mktemp("data")
    write_flow_dataset(root, profile, {"train": 384, "val": 128, "test": 128}, seed=11)
    write_collision_dataset(root, "40hz", {"train": 256, "val": 96, "test": 96}, seed=11)
    return root


@pytest.fixture(scope="session")
def flow_run(data_root: Path, tmp_path_factory: pytest.TempPathFactory):
    pytest.importorskip("torch", reason="torch (the `train` extra) is not installed")
    from onboard_agent.learn.train import TrainConfig, train

    cfg = TrainConfig(task="flow", profile=PROFILE, arch="nano", data_root=data_root,
                      runs_root=tmp_path_factory.mktemp("runs"), epochs=15, batch_size=64,
                      lr=2e-3, patience=15, progress=False, seed=3)
    return train(cfg)


@pytest.fixture(scope="session")
def collision_run(data_root: Path, tmp_path_factory: pytest.TempPathFactory):
    pytest.importorskip("torch", reason="torch (the `train` extra) is not installed")
    from onboard_agent.learn.train import TrainConfig, train

    cfg = TrainConfig.collision_defaults("40hz", data_root=data_root, epochs=8, lr=1e-3,
                                         batch_size=64, runs_root=tmp_path_factory.mktemp("r"),
                                         progress=False)
    return train(cfg)

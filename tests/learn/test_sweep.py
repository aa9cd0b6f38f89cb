"""The Table 2 sweep: valid variant profiles, training on the variants that have data."""

from __future__ import annotations

import pytest

pytest.importorskip("torch", reason="torch (the `train` extra) is not installed")

from pathlib import Path

from fakedata import write_flow_dataset

from onboard_agent.learn.sweep import TABLE2, run_sweep, variant_dict, write_variants
from onboard_agent.radar.profile import load_profile, profile_from_dict


def test_variants_are_valid_profiles_with_the_row_parameters(tmp_path: Path) -> None:
    paths = write_variants(tmp_path)
    assert len(paths) == len(TABLE2) == 5
    for row, path in zip(TABLE2, paths, strict=True):
        p = load_profile(path)
        assert p.name == row.name
        assert p.heatmap_shape == (2, row.m, row.n)
        assert p.flow.range_subsample == row.k
        assert abs(p.realised_integration_ms - row.t_int_ms) < 1.0
        assert p.update_rate_hz == 15.0


@pytest.mark.slow
def test_sweep_trains_rows_with_data_and_reports_missing(tmp_path: Path) -> None:
    row = TABLE2[4]
    profile = profile_from_dict(variant_dict(row), row.name)
    write_flow_dataset(tmp_path, profile, {"train": 48, "val": 16, "test": 8}, seed=2)
    md, missing = run_sweep(tmp_path, tmp_path / "out",
                            {"epochs": 1, "batch_size": 16, "progress": False})
    assert missing == [r.name for r in TABLE2[:4]]
    text = md.read_text()
    last = text.strip().splitlines()[-1]
    assert last.startswith("| 140 ms | 6 | 60 | 4 | 24, 24 |") and "no data" not in last
    assert text.count("no data") == 8

"""`batmobility replay` and `record` against hostile capture folders (issue 23): each is a
one-line error (exit 2, no traceback) and leaves no output file behind."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import pytest
from helpers import run_cli

from onboard_agent.paths import PROFILES


@pytest.fixture(scope="module")
def capture(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("cap") / "down"
    res = run_cli("sim", "--profile", "40hz", "--radar", "down", "--scene", "carpet",
                  "--seconds", "0.3", "--seed", "4", "--out", str(out), timeout=120)
    assert res.returncode == 0, res.stderr
    return out


@pytest.fixture
def copy(capture: Path, tmp_path: Path) -> Path:
    dst = tmp_path / "cap"
    shutil.copytree(capture, dst)
    return dst


def refused(folder: Path, tmp_path: Path, *words: str) -> None:
    out = tmp_path / "pred.csv"
    res = run_cli("replay", str(folder), "--out", str(out), timeout=30)
    assert res.returncode == 2, (res.returncode, res.stderr)
    assert "Traceback" not in res.stderr and len(res.stderr.strip().splitlines()) == 1, res.stderr
    for w in words:
        assert w in res.stderr, res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cap"]  # no CSV, no partial file


def test_the_fixture_replays(copy: Path, tmp_path: Path) -> None:
    res = run_cli("replay", str(copy), "--out", str(tmp_path / "ok.csv"), timeout=120)
    assert res.returncode == 0, res.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cap", "ok.csv"]


def test_a_binary_cfg_is_one_line(copy: Path, tmp_path: Path) -> None:
    (copy / "radar.cfg").write_bytes(b"\x89PNG\r\n\x1a\n\xff\xfe" + bytes(64))
    refused(copy, tmp_path, "radar.cfg", "not UTF-8")


def test_a_raw_file_linked_to_dev_zero_is_refused(copy: Path, tmp_path: Path) -> None:
    for f in copy.glob("*.bin"):
        f.unlink()
    os.symlink("/dev/zero", copy / "adc_data_Raw_0.bin")
    refused(copy, tmp_path, "adc_data_Raw_0.bin", "not a regular file")


def test_an_empty_raw_file_is_refused(copy: Path, tmp_path: Path) -> None:
    for f in copy.glob("*.bin"):
        f.write_bytes(b"")
    refused(copy, tmp_path, "empty")


def test_a_cfg_linked_to_dev_zero_is_refused(copy: Path, tmp_path: Path) -> None:
    (copy / "radar.cfg").unlink()
    os.symlink("/dev/zero", copy / "radar.cfg")
    refused(copy, tmp_path, "radar.cfg", "not a regular file")


def test_a_profile_path_in_capture_toml_is_no_path(copy: Path, tmp_path: Path) -> None:
    meta = copy / "capture.toml"
    text = meta.read_text()
    assert 'profile = "40hz"' in text
    meta.write_text(text.replace('profile = "40hz"', f'profile = "{PROFILES / "40hz.toml"}"'))
    refused(copy, tmp_path, "profile")


def test_record_refuses_a_binary_cfg(tmp_path: Path) -> None:
    cfg = tmp_path / "bin.cfg"
    cfg.write_bytes(b"\xff\xfe\x00" * 10)
    res = run_cli("record", "--source", f"sim://point?cfg={cfg}", "--out", str(tmp_path / "o"),
                  "--frames", "2", timeout=60)
    assert res.returncode == 2 and "not UTF-8" in res.stderr, res.stderr
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "o").exists()

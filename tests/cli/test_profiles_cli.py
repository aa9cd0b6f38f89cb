"""The foundation CLI: `batmobility profiles`, `profiles check`, `cfg` (as a user runs them)."""

from __future__ import annotations

from pathlib import Path

from helpers import run_cli

DATA = Path(__file__).parents[1] / "radar" / "data"




def test_profiles_table_lists_all_profiles() -> None:
    res = run_cli("profiles")
    assert res.returncode == 0, res.stderr
    head = res.stdout.splitlines()[0].split()
    assert head == ["15hz", "30hz", "40hz", "50hz"]
    assert "down: v_max (m/s, TDM)" in res.stdout


def test_cfg_prints_complete_ti_config() -> None:
    res = run_cli("cfg", "40hz", "--radar", "down")
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert "% Platform:xWR68xx" in lines
    assert lines[-1] == "sensorStart" and "sensorStop" in lines
    assert "chirpCfg 2 2 0 0 0 0 0 4" in lines


def test_check_reports_limit_without_traceback(tmp_path: Path) -> None:
    bad = tmp_path / "bad.cfg"
    bad.write_text((DATA / "6843ods_doppler_v0.cfg").read_text().replace(
        "profileCfg 0 60 460 7 40 0 0 100", "profileCfg 0 60 460 7 60 0 0 100"))
    res = run_cli("profiles", "check", str(bad))
    assert res.returncode == 2
    assert "Traceback" not in res.stderr
    assert "ramp end 60 us x slope 100 MHz/us = 6.00 GHz exceeds the 4 GHz band of" in res.stderr


def test_check_accepts_valid_cfg_and_profile() -> None:
    res = run_cli("profiles", "check", str(DATA / "1843_doppler_v0.cfg"))
    assert res.returncode == 0, res.stderr
    assert "valid for iwr1843boost" in res.stdout
    res = run_cli("profiles", "check", "configs/profiles/50hz.toml")
    assert res.returncode == 0, res.stderr


def test_help_teaches() -> None:
    res = run_cli("--help")
    assert res.returncode == 0
    assert "profiles" in res.stdout and "cfg" in res.stdout

"""Sensor CLI sessions over a pty against the TI demo CLI emulator."""

from __future__ import annotations

import time
from pathlib import Path

import pytest

from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.sensor import SensorCli, SensorError, cfg_commands, classify
from onboard_agent.sim.radar.sensor_emulator import SensorEmulator

DATA = Path(__file__).parent / "data"
ODS_CFG = (DATA / "6843ods_doppler_v0.cfg").read_text()


def test_classify_and_cfg_commands() -> None:
    assert classify("Done") == "done"
    assert classify("Error -1") == "error"
    assert classify("Error: profileCfg is bad") is None
    assert classify("'foo' is not recognized as a CLI command") == "unknown"
    assert classify("Ignored: Sensor is already stopped") is None
    cmds = cfg_commands("% c\n\nsensorStop\n  flushCfg \n")
    assert cmds == [(3, "sensorStop"), (4, "flushCfg")]


def test_full_session_starts_the_sensor() -> None:
    started: list[RadarConfig] = []
    with SensorEmulator("xwr6843isk-ods", on_start=started.append) as emu, \
            SensorCli(emu.port, timeout_s=1.0) as cli:
        cli.configure(ODS_CFG, "6843ods_doppler_v0.cfg")
        assert emu.running and len(started) == 1
        assert started[0].tx_order == [1, 2, 4] and started[0].samples == 64
        first = cli.log[0]
        assert first.line == "sensorStop" and first.text == [
            "Ignored: Sensor is already stopped", "Done"]
        cli.stop()
        assert not emu.running
        cli.start(reconfigure=False)
        assert emu.running and len(started) == 2
        sent = [ln for _, ln in cfg_commands(ODS_CFG)]
        assert emu.received[: len(sent)] == sent


def test_error_names_the_failing_line() -> None:
    bad = ODS_CFG.replace("chirpCfg 1 1 0 0 0 0 0 2", "chirpCfg 1 1 3 0 0 0 0 2")
    with SensorEmulator("xwr6843isk-ods") as emu, SensorCli(emu.port, timeout_s=1.0) as cli, \
            pytest.raises(SensorError, match=r"x\.cfg line 11: radar refused 'chirpCfg 1 1 3"):
        cli.configure(bad, "x.cfg")
    assert not emu.running


def test_out_of_limit_chirp_is_refused_at_start() -> None:
    bad = ODS_CFG.replace("profileCfg 0 60 460 7 40 0 0 100 1 64 2000 0 0 30",
                          "profileCfg 0 60 460 7 40 0 0 300 1 64 2000 0 0 30")
    with SensorEmulator("xwr6843isk-ods") as emu, SensorCli(emu.port, timeout_s=1.0) as cli, \
            pytest.raises(SensorError, match=r"sensorStart.*freqSlopeConst: 300 MHz/us"):
        cli.configure(bad)
    assert not emu.running


def test_unknown_command_and_comment() -> None:
    with SensorEmulator("iwr1843boost") as emu, SensorCli(emu.port, timeout_s=1.0) as cli:
        assert cli.send("% hello").status == "skipped"
        with pytest.raises(SensorError, match="not recognized"):
            cli.check("frobnicate 1 2")
        with pytest.raises(SensorError, match="Error -1"):
            cli.check("chirpCfg 0 0 0 0 0 0 0 1")  # profile 0 does not exist yet


def test_silent_radar_times_out_after_retries() -> None:
    with SensorEmulator("iwr1843boost", silent=True) as emu, \
            SensorCli(emu.port, timeout_s=0.1, retries=2) as cli:
        t = time.monotonic()
        with pytest.raises(SensorError, match=r"not answer 'sensorStop' within 0.1 s \(3 tries"):
            cli.stop()
        assert time.monotonic() - t >= 0.3
        assert emu.received == [] and len(emu.lines) == 0


def test_absent_port_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(SensorError, match="cannot be opened"):
        SensorCli(str(tmp_path / "ttyACM9"))


def test_reconfigure_changes_frames_but_not_channels() -> None:
    started: list[RadarConfig] = []
    faster = ODS_CFG.replace("frameCfg 0 2 20 0 33 1 0", "frameCfg 0 2 16 0 25 1 0")
    two_rx = ODS_CFG.replace("channelCfg 15 7 0", "channelCfg 3 7 0")
    with SensorEmulator("xwr6843isk-ods", on_start=started.append) as emu, \
            SensorCli(emu.port, timeout_s=1.0) as cli:
        cli.configure(ODS_CFG)
        cli.reconfigure(faster, "faster.cfg")
        assert [r.frame_period_ms for r in started] == [33, 25]
        assert started[1].loops_per_frame == 16 and emu.running
        with pytest.raises(SensorError, match=r"two_rx\.cfg line 6: .*channelCfg.*reboot"):
            cli.reconfigure(two_rx, "two_rx.cfg")
        assert not emu.running

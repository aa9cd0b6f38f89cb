"""TI mmWave SDK 3.x CLI configuration files (.cfg): parse, export, and map to RadarConfig.

A .cfg is a list of CLI commands, one per line; ``%`` lines are comments. :func:`parse_cfg`
keeps every line (known commands are checked for their argument count, unknown ones are kept
and reported in ``TiCfg.warnings``), so ``parse_cfg(text).text() == text`` for any text this
module writes. :func:`cfg_text` writes the complete configuration the SDK demo needs for raw
LVDS streaming of one :class:`RadarConfig`; :func:`radar_config_from_cfg` reads the data-path
settings back (profileCfg, chirpCfg, frameCfg, channelCfg, adcCfg, adcbufCfg,
compRangeBiasAndRxChanPhase). Export -> parse -> export is identical.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from onboard_agent import __version__
from onboard_agent.errors import ConfigError
from onboard_agent.radar.boards import available_boards, load_board
from onboard_agent.radar.chirp import ADC_BITS_CODES, ADC_FORMAT_CODES, RadarConfig
from onboard_agent.tomlio import load_model

# Argument counts of the SDK 3.5 demo commands (xwr68xx / xwr18xx mmw demo): exact count, or
# (min, max). Commands not listed are kept verbatim with a warning.
ARG_COUNTS: dict[str, int | tuple[int, int]] = {
    "sensorStop": 0,
    "flushCfg": 0,
    "sensorStart": (0, 1),
    "dfeDataOutputMode": 1,
    "channelCfg": 3,
    "adcCfg": 2,
    "adcbufCfg": 5,
    "lowPower": 2,
    "profileCfg": 14,
    "chirpCfg": 8,
    "frameCfg": 7,
    "advFrameCfg": 5,
    "subFrameCfg": 10,
    "lvdsStreamCfg": 4,
    "guiMonitor": 7,
    "cfarCfg": 9,
    "multiObjBeamForming": 3,
    "calibDcRangeSig": 5,
    "clutterRemoval": 2,
    "compRangeBiasAndRxChanPhase": (9, 25),
    "measureRangeBiasAndRxChanPhase": 3,
    "aoaFovCfg": 5,
    "cfarFovCfg": 4,
    "extendedMaxVelocity": 2,
    "bpmCfg": 4,
    "CQRxSatMonitor": 5,
    "CQSigImgMonitor": 3,
    "analogMonitor": 2,
    "calibData": 3,
    "configDataPort": 2,
    "queryDemoStatus": 0,
}
REQUIRED = ("channelCfg", "adcCfg", "adcbufCfg", "profileCfg", "chirpCfg", "frameCfg")
PLATFORM_BOARDS = {"xWR68xx": "xwr6843isk-ods", "xWR18xx": "iwr1843boost"}
COMMENT = "%"


@dataclass
class CfgLine:
    """One CLI line: ``command`` and its argument tokens, or a comment (command ``%``)."""

    command: str
    args: list[str] = field(default_factory=list)
    line_no: int = 0

    def text(self) -> str:
        if self.command == COMMENT:
            return "%" + (self.args[0] if self.args else "")
        return " ".join([self.command, *self.args])


@dataclass
class TiCfg:
    """A parsed .cfg: every line in order, plus warnings about lines kept unchecked."""

    lines: list[CfgLine]
    source: str = "cfg"
    warnings: list[str] = field(default_factory=list)

    def text(self) -> str:
        return "\n".join(line.text() for line in self.lines) + "\n"

    def all(self, command: str) -> list[CfgLine]:
        return [line for line in self.lines if line.command == command]

    def get(self, command: str) -> CfgLine | None:
        found = self.all(command)
        return found[-1] if found else None

    def comments(self) -> list[str]:
        return [line.args[0] if line.args else "" for line in self.all(COMMENT)]

    def platform(self) -> str | None:
        """The ``% Platform:xWR68xx`` header the mmWave Visualizer writes, if present."""
        for c in self.comments():
            key, _, value = c.strip().partition(":")
            if key.strip().lower() == "platform" and value.strip():
                return value.strip()
        return None

    def board_guess(self) -> str | None:
        """Board name from the platform header or the start frequency."""
        for c in self.comments():
            key, _, value = c.strip().partition(":")
            if key.strip().lower() == "board" and value.strip() in available_boards():
                return value.strip()
        platform = self.platform()
        if platform in PLATFORM_BOARDS:
            return PLATFORM_BOARDS[platform]
        prof = self.get("profileCfg")
        if prof is not None:
            try:
                f0 = float(prof.args[1])
            except (IndexError, ValueError):
                return None
            for name in available_boards():
                lo, hi = load_board(name).band_ghz
                if lo <= f0 < hi:
                    return name
        return None


def parse_cfg(text: str, source: str = "cfg") -> TiCfg:
    """Parse .cfg text. Wrong argument counts are a :class:`ConfigError` naming the line."""
    lines: list[CfgLine] = []
    warnings: list[str] = []
    problems: list[str] = []
    for no, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if not stripped:
            continue
        if stripped.startswith(COMMENT):
            lines.append(CfgLine(COMMENT, [stripped[1:]], no))
            continue
        tokens = stripped.split()
        cmd, args = tokens[0], tokens[1:]
        expected = ARG_COUNTS.get(cmd)
        if expected is None:
            warnings.append(f"line {no}: unknown command {cmd!r} kept unchecked")
        else:
            lo, hi = (expected, expected) if isinstance(expected, int) else expected
            if not lo <= len(args) <= hi:
                want = str(lo) if lo == hi else f"{lo}..{hi}"
                problems.append(f"line {no}: {cmd} takes {want} arguments, got {len(args)}")
        lines.append(CfgLine(cmd, args, no))
    if problems:
        raise ConfigError(problems, source)
    return TiCfg(lines, source, warnings)


def _num(tok: str, cmd: CfgLine, index: int, name: str) -> float:
    try:
        value = float(tok)
    except ValueError:
        raise ConfigError(
            f"line {cmd.line_no}: {cmd.command} {name} {tok!r} is not a number"
        ) from None
    if not math.isfinite(value):
        raise ConfigError(f"line {cmd.line_no}: {cmd.command} {name} {tok!r} is not finite")
    return value


def _int(tok: str, cmd: CfgLine, index: int, name: str) -> int:
    value = _num(tok, cmd, index, name)
    if value != int(value):
        raise ConfigError(f"line {cmd.line_no}: {cmd.command} {name} {tok!r} must be an integer")
    return int(value)


def fmt(value: float) -> str:
    """A number as the CLI reads it: integers without a point, floats at full precision."""
    if float(value).is_integer():
        return str(int(value))
    return repr(float(value))


def radar_config_from_cfg(cfg: TiCfg, board: str | None = None) -> RadarConfig:
    """Read the data-path settings of a single-profile, legacy-frame .cfg.

    ``board`` defaults to :meth:`TiCfg.board_guess`. Missing commands, advanced frames,
    several profiles in one frame and inconsistent settings are :class:`ConfigError`s.
    """
    try:
        return _radar_config(cfg, board)
    except ConfigError as exc:
        if exc.source is None:
            raise ConfigError(exc.problems, cfg.source) from None
        raise


def _radar_config(cfg: TiCfg, board: str | None) -> RadarConfig:
    src = cfg.source
    missing = [c for c in REQUIRED if cfg.get(c) is None]
    if missing:
        raise ConfigError(f"missing required command(s): {', '.join(missing)}", src)
    mode = cfg.get("dfeDataOutputMode")
    if mode is not None and mode.args and mode.args[0] != "1":
        raise ConfigError(
            f"dfeDataOutputMode {mode.args[0]}: only 1 (legacy frames) is supported", src
        )
    board_name = board or cfg.board_guess()
    if board_name is None:
        raise ConfigError(
            "cannot tell the board: add '% board: <name>' or pass --board "
            f"({', '.join(available_boards())})",
            src,
        )
    ch = cfg.get("channelCfg")
    adc = cfg.get("adcCfg")
    buf = cfg.get("adcbufCfg")
    frame = cfg.get("frameCfg")
    assert ch is not None and adc is not None and buf is not None and frame is not None
    rx_mask = _int(ch.args[0], ch, 0, "rxChannelEn")
    tx_en = _int(ch.args[1], ch, 1, "txChannelEn")
    bits_code = _int(adc.args[0], adc, 0, "numADCBits")
    fmt_code = _int(adc.args[1], adc, 1, "adcOutputFmt")
    bits = {v: k for k, v in ADC_BITS_CODES.items()}.get(bits_code)
    adc_format = {v: k for k, v in ADC_FORMAT_CODES.items()}.get(fmt_code)
    if bits is None:
        raise ConfigError(f"line {adc.line_no}: adcCfg numADCBits {bits_code} not in 0/1/2", src)
    if adc_format is None:
        raise ConfigError(f"line {adc.line_no}: adcCfg adcOutputFmt {fmt_code} not in 0/1/2", src)
    buf_real = _int(buf.args[1], buf, 1, "adcOutputFmt")
    if (buf_real == 1) != (adc_format == "real"):
        raise ConfigError(
            f"line {buf.line_no}: adcbufCfg adcOutputFmt {buf_real} "
            f"({'real' if buf_real else 'complex'}) contradicts adcCfg adcOutputFmt "
            f"{fmt_code} ({adc_format})",
            src,
        )
    iq_swap = _int(buf.args[2], buf, 2, "SampleSwap") == 1
    c_start = _int(frame.args[0], frame, 0, "chirpStartIdx")
    c_end = _int(frame.args[1], frame, 1, "chirpEndIdx")
    loops = _int(frame.args[2], frame, 2, "numLoops")
    n_frames = _int(frame.args[3], frame, 3, "numFrames")
    period = _num(frame.args[4], frame, 4, "framePeriodicity")
    chirps: dict[int, tuple[int, int]] = {}
    for line in cfg.all("chirpCfg"):
        s = _int(line.args[0], line, 0, "startIdx")
        e = _int(line.args[1], line, 1, "endIdx")
        prof_id = _int(line.args[2], line, 2, "profileId")
        mask = _int(line.args[7], line, 7, "txEnable")
        for idx in range(s, e + 1):
            chirps[idx] = (prof_id, mask)
    order: list[int] = []
    prof_ids: set[int] = set()
    for idx in range(c_start, c_end + 1):
        if idx not in chirps:
            raise ConfigError(
                f"line {frame.line_no}: frameCfg uses chirp {idx}, which no chirpCfg defines", src
            )
        prof_ids.add(chirps[idx][0])
        order.append(chirps[idx][1])
    if len(prof_ids) != 1:
        raise ConfigError(
            f"line {frame.line_no}: frameCfg mixes profiles {sorted(prof_ids)}; one is supported",
            src,
        )
    prof_id = prof_ids.pop()
    prof = next(
        (p for p in cfg.all("profileCfg") if p.args and p.args[0] == str(prof_id)), None
    )
    if prof is None:
        raise ConfigError(f"chirpCfg uses profile {prof_id}, which no profileCfg defines", src)
    for m in order:
        if not m & tx_en:
            raise ConfigError(
                f"chirpCfg txEnable {m} uses a TX that channelCfg txChannelEn {tx_en} disables",
                src,
            )
    a = prof.args
    comp = cfg.get("compRangeBiasAndRxChanPhase")
    bias = 0.0
    phase: tuple[float, ...] = (1.0, 0.0) * 12
    if comp is not None:
        vals = [_num(t, comp, i, "value") for i, t in enumerate(comp.args)]
        bias = vals[0]
        pairs = vals[1:]
        if len(pairs) not in (16, 24) and len(pairs) != 8:
            raise ConfigError(
                f"line {comp.line_no}: compRangeBiasAndRxChanPhase needs the bias and 8, 16 or 24 "
                f"numbers, got {len(pairs)}",
                src,
            )
        phase = tuple(pairs + [1.0, 0.0] * ((24 - len(pairs)) // 2))
    fields = {
        "board": board_name,
        "start_freq_ghz": _num(a[1], prof, 1, "startFreq"),
        "idle_us": _num(a[2], prof, 2, "idleTime"),
        "adc_start_us": _num(a[3], prof, 3, "adcStartTime"),
        "ramp_end_us": _num(a[4], prof, 4, "rampEndTime"),
        "tx_backoff_db": _int(a[5], prof, 5, "txOutPower"),
        "tx_phase_shifter": _int(a[6], prof, 6, "txPhaseShifter"),
        "slope_mhz_us": _num(a[7], prof, 7, "freqSlopeConst"),
        "tx_start_us": _num(a[8], prof, 8, "txStartTime"),
        "samples": _int(a[9], prof, 9, "numAdcSamples"),
        "sample_rate_ksps": _num(a[10], prof, 10, "digOutSampleRate"),
        "hpf1": _int(a[11], prof, 11, "hpfCornerFreq1"),
        "hpf2": _int(a[12], prof, 12, "hpfCornerFreq2"),
        "rx_gain_db": _int(a[13], prof, 13, "rxGain") & 0x3F,
        "tx_order": order,
        "rx_mask": rx_mask,
        "adc_bits": bits,
        "adc_format": adc_format,
        "iq_swap": iq_swap,
        "loops_per_frame": loops,
        "frame_period_ms": period,
        "num_frames": n_frames,
        "range_bias_m": bias,
        "rx_phase_comp": phase,
    }
    return load_model(RadarConfig, fields, src)


def raw_streaming_problems(cfg: TiCfg) -> list[str]:
    """Why this .cfg would not stream plain raw ADC data over LVDS (empty = it does)."""
    lv = cfg.get("lvdsStreamCfg")
    if lv is None:
        return ["lvdsStreamCfg missing: the radar streams no raw ADC data"]
    p = []
    header, data_fmt, sw = lv.args[1], lv.args[2], lv.args[3]
    if data_fmt != "1":
        p.append(f"lvdsStreamCfg dataFmt {data_fmt}: raw ADC capture needs 1 (ADC)")
    if header != "0":
        p.append(f"lvdsStreamCfg enableHeader {header}: HSI headers are not supported, use 0")
    if sw != "0":
        p.append(f"lvdsStreamCfg enableSW {sw}: software (point cloud) stream unsupported, use 0")
    return p


def cfg_lines(radar: RadarConfig) -> list[CfgLine]:
    """The complete SDK demo configuration for raw LVDS streaming of ``radar``."""
    board = load_board(radar.board)
    r = radar

    def line(cmd: str, *args: float | str) -> CfgLine:
        return CfgLine(cmd, [a if isinstance(a, str) else fmt(a) for a in args])

    out = [
        CfgLine(COMMENT, [f" Created by BatMobility {__version__} for SDK ver:03.05"]),
        CfgLine(COMMENT, [f" Platform:{board.platform}"]),
        CfgLine(COMMENT, [f" board: {board.name}"]),
        CfgLine(
            COMMENT,
            [
                f" range res {r.range_resolution_m:.4f} m, max range {r.max_range_m:.2f} m, "
                f"v_max {r.v_max_m_s:.3f} m/s (TDM), frame {r.frame_period_ms:.3f} ms"
            ],
        ),
        line("sensorStop"),
        line("flushCfg"),
        line("dfeDataOutputMode", 1),
        line("channelCfg", r.rx_mask, r.tx_mask, 0),
        line("adcCfg", ADC_BITS_CODES[r.adc_bits], ADC_FORMAT_CODES[r.adc_format]),
        line("adcbufCfg", -1, 1 if r.adc_format == "real" else 0, int(r.iq_swap), 1, 1),
        line(
            "profileCfg", 0, r.start_freq_ghz, r.idle_us, r.adc_start_us, r.ramp_end_us,
            r.tx_backoff_db, r.tx_phase_shifter, r.slope_mhz_us, r.tx_start_us, r.samples,
            r.sample_rate_ksps, r.hpf1, r.hpf2, r.rx_gain_db,
        ),
    ]
    for i, mask in enumerate(r.tx_order):
        out.append(line("chirpCfg", i, i, 0, 0, 0, 0, 0, mask))
    out += [
        line("frameCfg", 0, r.num_tx - 1, r.loops_per_frame, r.num_frames, r.frame_period_ms, 1, 0),
        line("lowPower", 0, 0),
        line("guiMonitor", -1, 0, 0, 0, 0, 0, 0),
        line("cfarCfg", -1, 0, 2, 8, 4, 3, 0, 15, 1),
        line("cfarCfg", -1, 1, 0, 8, 4, 4, 1, 15, 1),
        line("multiObjBeamForming", -1, 1, 0.5),
        line("clutterRemoval", -1, 0),
        line("calibDcRangeSig", -1, 0, -5, 8, 256),
        line("extendedMaxVelocity", -1, 0),
    ]
    if board.platform == "xWR68xx":
        out.append(line("bpmCfg", -1, 0, 0, 1))
    sat_slices = max(1, min(127, int(r.adc_time_us / 0.64) - 1))
    img_slices = max(1, min(127, r.samples // 2 - 1))
    out += [
        line("lvdsStreamCfg", -1, 0, 1, 0),
        line("compRangeBiasAndRxChanPhase", r.range_bias_m, *r.rx_phase_comp),
        line("measureRangeBiasAndRxChanPhase", 0, 1.5, 0.2),
        line("CQRxSatMonitor", 0, 3, 4, sat_slices, 0),
        line("CQSigImgMonitor", 0, img_slices, 4),
        line("analogMonitor", 0, 0),
        line("aoaFovCfg", -1, -90, 90, -90, 90),
        line("cfarFovCfg", -1, 0, 0, round(r.max_range_m, 2)),
        line("cfarFovCfg", -1, 1, -round(r.v_max_m_s, 2), round(r.v_max_m_s, 2)),
        line("calibData", 0, 0, 0),
        line("sensorStart"),
    ]
    return out


def cfg_text(radar: RadarConfig) -> str:
    """The .cfg text of ``radar`` (what ``batmobility cfg`` prints)."""
    return TiCfg(cfg_lines(radar)).text()

"""Capture folders (architecture.md 4.3): crash-safe writing and reading of all four raw layouts.

A folder holds ``radar.cfg`` (the TI CLI configuration the sensor ran), ``capture.toml``
(board, role, optional profile and ``iq_layout``, start time, notes) and raw ``*.bin`` files
concatenated in name order (``_Raw_2`` before ``_Raw_10``). ``iq_layout``:

- ``lvds`` (default): headerless bytes in the radar's LVDS order (what the DCA1000 sends in
  raw mode; what :class:`CaptureWriter` writes);
- ``dca1000-cli``: headerless, reordered by TI's DCA1000 CLI (reorderEnable=1) from the
  2-lane ``[A0 A1 B0 B1]`` groups to ``[A0 B0 A1 B1]`` (complex formats; real data is kept);
- ``studio-raw``: mmWave Studio / CLI ``adc_data_Raw_<i>.bin`` with per-packet records
  ``[seq u32][size u32][byte_count u48][payload]``, reassembled like the UDP stream (lost
  packets zero-filled, frames flagged);
- ``studio``: mmWave Studio's post-processed ``adc_data.bin`` (headerless, LVDS order).

Writing: ``radar.cfg`` and ``capture.toml`` are written first (atomically: temp file then
rename), then each frame is appended to the raw file and flushed, and fsync'ed at least once
a second; so a crash loses at most the frame being written and the folder replays (a partial
last frame comes back zero-padded and flagged incomplete). Disk-full and permission errors
are :class:`CaptureError` naming the file.
"""

from __future__ import annotations

import datetime as dt
import os
import re
import struct
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO, Literal

import numpy as np
import tomli_w
from pydantic import BaseModel, ConfigDict, Field

from onboard_agent.errors import ConfigError, UserError
from onboard_agent.inputs import read_text, regular_file
from onboard_agent.names import Name
from onboard_agent.radar.cfg import parse_cfg, radar_config_from_cfg, raw_streaming_problems
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.cube import CubeAssembler, RadarFrame
from onboard_agent.radar.receiver import RawFrame, ReceiverStats, StreamReassembler
from onboard_agent.tomlio import load_model, read_toml

IqLayout = Literal["lvds", "dca1000-cli", "studio-raw", "studio"]
CFG_NAME = "radar.cfg"
META_NAME = "capture.toml"
RAW_NAME = "adc_data_Raw_{}.bin"
STUDIO_RECORD_HEADER = 14  # seq u32, size u32, byte_count u48
MAX_FILE_BYTES = 1 << 30
STUDIO_FIRST_RECORD = struct.pack("<II", 1, 1456) + bytes(6)


class CaptureError(UserError):
    """A capture folder that cannot be written or read."""


class CaptureMeta(BaseModel):
    """``capture.toml``."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    board: str
    role: Literal["down", "front"]
    profile: Name | None = Field(default=None, description="a shipped profile's name")
    iq_layout: IqLayout = "lvds"
    start_time: dt.datetime | None = None
    notes: str = ""
    source: str = Field(default="", description="the source string it was recorded from")
    stats: dict[str, int] = Field(default_factory=dict, description="recording counters")


def _natural_key(path: Path) -> list[Any]:
    return [int(t) if t.isdigit() else t for t in re.split(r"(\d+)", path.name)]


def _atomic_write(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    try:
        with tmp.open("wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        raise CaptureError(f"cannot write {path}: {exc.strerror or exc}") from None


def _meta_toml(meta: CaptureMeta) -> bytes:
    data = meta.model_dump(mode="python", exclude_none=True)
    if meta.start_time is not None:
        data["start_time"] = meta.start_time
    return tomli_w.dumps(data).encode()


class CaptureWriter:
    """Writes one capture folder; ``out`` must not exist or be empty."""

    def __init__(
        self,
        out: Path,
        cfg_text: str,
        meta: CaptureMeta,
        max_file_bytes: int = MAX_FILE_BYTES,
        fsync_every_s: float = 1.0,
    ) -> None:
        self.out = Path(out)
        self.meta = meta
        self.max_file_bytes = max_file_bytes
        self.fsync_every_s = fsync_every_s
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise CaptureError(f"cannot create {self.out}: {exc.strerror or exc}") from None
        if any(self.out.iterdir()):
            raise CaptureError(f"{self.out} is not empty; record into a new folder")
        if meta.start_time is None:
            self.meta = meta.model_copy(update={"start_time": dt.datetime.now(dt.UTC)})
        _atomic_write(self.out / CFG_NAME, cfg_text.encode())
        _atomic_write(self.out / META_NAME, _meta_toml(self.meta))
        self.frames = 0
        self.flagged = 0
        self._file_index = 0
        self._fh: BinaryIO | None = None
        self._file_bytes = 0
        self._last_sync = time.monotonic()

    def _open_next(self) -> BinaryIO:
        path = self.out / RAW_NAME.format(self._file_index)
        try:
            fh = path.open("ab")
        except OSError as exc:
            raise CaptureError(f"cannot write {path}: {exc.strerror or exc}") from None
        self._file_index += 1
        self._file_bytes = 0
        return fh

    def write(self, data: bytes, zero_filled: bool = False) -> None:
        """Append one frame's raw bytes (whole frames only, so splits fall on frames)."""
        if self._fh is None or self._file_bytes + len(data) > self.max_file_bytes:
            if self._fh is not None:
                self._sync()
                self._fh.close()
            self._fh = self._open_next()
        fh = self._fh
        try:
            fh.write(data)
            fh.flush()
            if time.monotonic() - self._last_sync >= self.fsync_every_s:
                self._sync()
        except OSError as exc:
            raise CaptureError(f"cannot write {fh.name}: {exc.strerror or exc}") from None
        self._file_bytes += len(data)
        self.frames += 1
        self.flagged += int(zero_filled)

    def _sync(self) -> None:
        if self._fh is not None:
            os.fsync(self._fh.fileno())
        self._last_sync = time.monotonic()

    def close(self, stats: dict[str, int] | None = None) -> None:
        """Finish: sync the raw file and rewrite capture.toml with the counters."""
        if self._fh is not None:
            try:
                self._sync()
                self._fh.close()
            except OSError as exc:
                raise CaptureError(f"cannot write {self._fh.name}: {exc.strerror or exc}") from None
            self._fh = None
        counters = {"frames": self.frames, "frames_flagged": self.flagged, **(stats or {})}
        self.meta = self.meta.model_copy(update={"stats": counters})
        _atomic_write(self.out / META_NAME, _meta_toml(self.meta))


def cli_to_lvds(words: np.ndarray) -> np.ndarray:
    """DCA1000 CLI reordered ``[A0 B0 A1 B1]`` groups -> LVDS ``[A0 A1 B0 B1]`` (int16)."""
    g = words.reshape(-1, 4)
    return np.ascontiguousarray(g[:, [0, 2, 1, 3]]).reshape(-1)


class CaptureReader:
    """Reads a capture folder: its RadarConfig, metadata and frames."""

    def __init__(self, path: Path, board: str | None = None) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise CaptureError(f"capture folder {self.path} does not exist")
        meta_path = self.path / META_NAME
        if not meta_path.exists():
            raise CaptureError(f"{meta_path} is missing (board, role and iq_layout live there)")
        read_text(meta_path, "capture metadata", CaptureError)  # regular, bounded, UTF-8
        self.meta = load_model(CaptureMeta, read_toml(meta_path), str(meta_path))
        cfg_path = self.path / CFG_NAME
        self.cfg_text = read_text(cfg_path, "capture cfg", CaptureError)
        cfg = parse_cfg(self.cfg_text, str(cfg_path))
        if cfg.get("lvdsStreamCfg") is not None:  # Studio folders may carry none
            problems = raw_streaming_problems(cfg)
            if problems:
                raise ConfigError(problems, str(cfg_path))
        self.radar: RadarConfig = radar_config_from_cfg(cfg, board or self.meta.board)
        self.files = self._raw_files()
        self.warnings: list[str] = []
        self._sniff()
        self.stats = ReceiverStats()

    def _sniff(self) -> None:
        """Warn when a headerless layout starts like a Studio packet dump (name clash)."""
        if self.meta.iq_layout == "studio-raw":
            return
        with self.files[0].open("rb") as fh:
            head = fh.read(STUDIO_RECORD_HEADER)
        if head == STUDIO_FIRST_RECORD:
            self.warnings.append(
                f"{self.files[0].name} starts like an mmWave Studio packet dump (seq 1, size "
                f"1456, byte_count 0) but capture.toml says iq_layout {self.meta.iq_layout!r}; "
                "set iq_layout = \"studio-raw\" if it is one"
            )

    def _raw_files(self) -> list[Path]:
        files = sorted(self.path.glob("*.bin"), key=_natural_key)
        layout = self.meta.iq_layout
        if layout in ("studio", "studio-raw"):
            raw = [f for f in files if "_Raw_" in f.name]
            post = [f for f in files if "_Raw_" not in f.name]
            files = raw if layout == "studio-raw" else (post or raw)
        if not files:
            raise CaptureError(f"{self.path} holds no raw *.bin file for iq_layout {layout!r}")
        if sum(regular_file(f, "raw file", CaptureError) for f in files) == 0:
            raise CaptureError(f"{self.path}: the raw *.bin files are empty (no frame to read)")
        return files

    @property
    def total_bytes(self) -> int:
        return sum(f.stat().st_size for f in self.files)

    def _chunks(self) -> Iterator[bytes]:
        for path in self.files:
            try:
                with path.open("rb") as fh:
                    while chunk := fh.read(1 << 20):
                        yield chunk
            except OSError as exc:
                raise CaptureError(f"cannot read {path}: {exc.strerror or exc}") from None

    def raw_frames(self) -> Iterator[RawFrame]:
        """Frames in LVDS byte order; a truncated last frame is zero-padded and flagged."""
        if self.meta.iq_layout == "studio-raw":
            yield from self._studio_raw_frames()
            return
        size = self.radar.bytes_per_frame
        reorder = self.meta.iq_layout == "dca1000-cli" and self.radar.is_complex
        buf = bytearray()
        index = 0
        for chunk in self._chunks():
            buf += chunk
            off = 0
            while len(buf) - off >= size:
                data = bytes(buf[off : off + size])
                off += size
                yield self._frame(data, index, reorder)
                index += 1
            del buf[:off]
        if buf:
            missing = size - len(buf)
            self.warnings.append(
                f"{self.files[-1].name}: the raw data end {len(buf)} bytes into frame {index} "
                f"(frame size {size} B from {CFG_NAME}); that frame is zero-padded and flagged"
            )
            buf += bytes(missing)
            frame = self._frame(bytes(buf), index, reorder)
            yield RawFrame(index, frame.data, missing, complete=False)

    @staticmethod
    def _frame(data: bytes, index: int, reorder: bool) -> RawFrame:
        if reorder:
            data = cli_to_lvds(np.frombuffer(data, "<i2")).tobytes()
        return RawFrame(index, data, 0)

    def _studio_raw_frames(self) -> Iterator[RawFrame]:
        reasm = StreamReassembler(self.radar.bytes_per_frame, stats=self.stats)
        buf = bytearray()
        for chunk in self._chunks():
            buf += chunk
            off = 0
            while len(buf) - off >= STUDIO_RECORD_HEADER:
                seq, size = struct.unpack_from("<II", buf, off)
                byte_count = int.from_bytes(buf[off + 8 : off + 14], "little")
                if size == 0 or size > 1472 or size % 2:
                    raise CaptureError(
                        f"{self.files[0].name}: packet record at byte {off} has size {size}, "
                        "outside 2..1472 (is iq_layout 'studio-raw' right?)"
                    )
                end = off + STUDIO_RECORD_HEADER + size
                if end > len(buf):
                    break
                yield from reasm.push(seq, byte_count, bytes(buf[off + 14 : end]))
                off = end
            del buf[:off]
        if buf:
            self.warnings.append(f"the last packet record is truncated ({len(buf)} bytes)")
        yield from reasm.finish()

    def frames(self) -> Iterator[RadarFrame]:
        """Assembled frames, as fast as they can be read."""
        asm = CubeAssembler(self.radar)
        for raw in self.raw_frames():
            yield asm.frame(raw)


"""The protocol's binary frame: one heatmap per WebSocket binary message (version
:data:`~onboard_agent.protocol.PROTOCOL_VERSION`, ``docs/protocol.md``): a fixed 44-byte
little-endian header (:data:`HEATMAP_HEADER`) followed by ``rows x cols`` uint8 pixels,
row-major. A bad header or size raises :class:`~onboard_agent.protocol.ProtocolError`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from onboard_agent.protocol import PROTOCOL_VERSION, ProtocolError

MAX_HEATMAP_SIDE = 512
"""Largest heatmap side (rows or columns) a binary frame may carry."""

HEATMAP_MAGIC = b"BH"
HEATMAP_HEADER = struct.Struct("<2sBBIdHHffffff")
"""magic, version, kind, frame, t, rows, cols, value lo/hi, row-axis lo/hi, col-axis lo/hi."""
HEATMAP_FIELDS: tuple[str, ...] = ("magic", "version", "kind", "frame", "t", "rows", "cols",
                                   "value_lo", "value_hi", "row_lo", "row_hi", "col_lo",
                                   "col_hi")
"""The names of :data:`HEATMAP_HEADER`'s fields, in order (the browser's decoder is generated
from both, groundstation/webgen.py)."""


class HeatmapKind(IntEnum):
    """What a binary frame holds (rows x cols)."""

    DOWN_X = 0
    """Downward doppler-angle, X sub-array: rows doppler (m/s), cols angle (deg)."""
    DOWN_Y = 1
    """Downward doppler-angle, Y sub-array: rows doppler (m/s), cols angle (deg)."""
    FRONT = 2
    """Forward Capon range-angle: rows range (m), cols azimuth (deg, + right)."""


@dataclass(frozen=True)
class Heatmap:
    """A heatmap quantised to uint8: pixel 0..255 maps linearly to ``value_range``.

    ``row_range`` / ``col_range`` give the axis values of the first and last row / column
    (m/s or m for rows, deg for columns), so a viewer can draw axes and sector lines.
    """

    kind: HeatmapKind
    frame: int
    t: float
    pixels: np.ndarray
    value_range: tuple[float, float] = (0.0, 1.0)
    row_range: tuple[float, float] = (0.0, 1.0)
    col_range: tuple[float, float] = (0.0, 1.0)

    def encode(self) -> bytes:
        """The binary frame: header then ``rows * cols`` uint8, row-major."""
        px = self.pixels
        if px.dtype != np.uint8 or px.ndim != 2:
            raise ProtocolError(
                f"heatmap pixels: need a 2-D uint8 array, got {px.dtype} {px.shape}"
            )
        rows, cols = px.shape
        _check_shape(rows, cols)
        if not 0 <= self.frame < 2**32:
            raise ProtocolError(f"heatmap frame: {self.frame} outside 0..2^32-1")
        nums = (self.t, *self.value_range, *self.row_range, *self.col_range)
        if not all(math.isfinite(v) for v in nums):
            raise ProtocolError(f"heatmap header: non-finite number in {nums}")
        head = HEATMAP_HEADER.pack(
            HEATMAP_MAGIC,
            PROTOCOL_VERSION,
            int(self.kind),
            self.frame,
            self.t,
            rows,
            cols,
            *self.value_range,
            *self.row_range,
            *self.col_range,
        )
        return head + np.ascontiguousarray(px).tobytes()


def _check_shape(rows: int, cols: int) -> None:
    for name, n in (("rows", rows), ("cols", cols)):
        if not 1 <= n <= MAX_HEATMAP_SIDE:
            raise ProtocolError(f"heatmap {name}: {n} outside 1..{MAX_HEATMAP_SIDE}")


def decode_heatmap(data: bytes) -> Heatmap:
    """Parse a binary heatmap frame; :class:`ProtocolError` on any header or size mismatch."""
    size = HEATMAP_HEADER.size
    if len(data) < size:
        raise ProtocolError(
            f"heatmap frame: {len(data)} bytes is shorter than the {size}-byte header"
        )
    magic, version, kind, frame, t, rows, cols, *ranges = HEATMAP_HEADER.unpack_from(data)
    if magic != HEATMAP_MAGIC:
        raise ProtocolError(f"heatmap magic: {magic!r}, expected {HEATMAP_MAGIC!r}")
    if version != PROTOCOL_VERSION:
        raise ProtocolError(f"heatmap version: {version}, this side speaks {PROTOCOL_VERSION}")
    if kind not in HeatmapKind._value2member_map_:
        raise ProtocolError(f"heatmap kind: {kind}, known kinds 0..{len(HeatmapKind) - 1}")
    _check_shape(rows, cols)
    if len(data) != size + rows * cols:
        raise ProtocolError(
            f"heatmap frame: {len(data)} bytes, header says {size} + {rows} x {cols}"
        )
    if not all(math.isfinite(v) for v in (t, *ranges)) or t < 0:
        raise ProtocolError(f"heatmap header: bad time or range in {(t, *ranges)}")
    px = np.frombuffer(data, dtype=np.uint8, offset=size).reshape(rows, cols)
    return Heatmap(
        kind=HeatmapKind(kind),
        frame=frame,
        t=t,
        pixels=px,
        value_range=(ranges[0], ranges[1]),
        row_range=(ranges[2], ranges[3]),
        col_range=(ranges[4], ranges[5]),
    )


def quantize(values: np.ndarray, lo: float, hi: float) -> np.ndarray:
    """Map ``values`` linearly from [lo, hi] to uint8 0..255, clipping outside."""
    if not hi > lo:
        raise ProtocolError(f"quantize: range [{lo}, {hi}] must be increasing")
    scaled = (np.asarray(values, dtype=np.float32) - lo) * (255.0 / (hi - lo))
    return np.clip(np.rint(scaled), 0, 255).astype(np.uint8)

"""Radar velocity -> PX4 OPTICAL_FLOW_RAD (106) + DISTANCE_SENSOR (132).

The runtime calls :meth:`FlowSender.send` once per downward update with

- ``vx, vy`` (m/s): the radar's velocity over the ground in the radar ARRAY frame of
  architecture.md 4.1 (+X from channel 1 toward channel 8, +Y from channel 8 toward channel 11);
- ``altitude_m``: the radar's range to the ground along its boresight (body-down slant range;
  PX4 applies the tilt itself, so it is not tilt-corrected here);
- ``quality`` 0..255 (0 = no valid flow) and ``integration_us``, the window the estimate covers.

Array -> body (FRD) uses the configured :class:`FlowMount`: ``flip`` mirrors the array Y axis,
then ``yaw_deg`` (0/90/180/270) rotates array X about body-down, measured from body forward
toward body right. Default (0, no flip): array X = body forward, array Y = body right.

PX4 convention (common.xml, https://mavlink.io/en/messages/common.html#OPTICAL_FLOW_RAD;
docs/px4.md): a
Doppler radar measures no rotation, so the gyro integrals are sent as 0.0 and

    integrated_x = -v_body_y * dt / r      (moving right -> negative)
    integrated_y = +v_body_x * dt / r      (moving forward -> positive)

with dt = integration_us * 1e-6 and r = altitude_m. ``distance`` carries r as well.
DISTANCE_SENSOR reports r in cm, type 3 (radar), orientation 25 (downward), the configured
min/max distance and covariance. Anything non-finite or outside :class:`FlowLimits` sends
quality 0 and zero flow (never NaN); an unusable altitude is sent as max + 1 cm with
signal_quality 1 (invalid), which PX4 rejects.

:class:`FlowSender` can also run a keep-alive: when the runtime stops calling ``send`` for
``stale_periods`` update periods (radar stream lost), it keeps sending quality-0 flow at the
profile rate so PX4 sees "no valid flow" instead of silence. The same thread sends each
DISTANCE_SENSOR ``range_hold_s`` after its flow (``flight.params.range_hold_s``: one
EKF2_RNG_DELAY for every profile); without the keep-alive running, or with no hold, the
range goes out with the flow.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

from onboard_agent.background import Background
from onboard_agent.flight import px4
from onboard_agent.flight.clock import Clock
from onboard_agent.flight.link import MavLink

Message = Any


class FlowMount(BaseModel):
    """How the downward radar's array frame sits on the body frame."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    yaw_deg: Literal[0, 90, 180, 270] = Field(
        default=0, description="array +X from body forward toward body right, deg"
    )
    flip: bool = Field(default=False, description="mirror the array Y axis before the yaw")

    def array_to_body(self, vx: float, vy: float) -> tuple[float, float]:
        """Array-frame (vx, vy) -> body FRD (forward, right), same units."""
        if self.flip:
            vy = -vy
        c, s = _COS_SIN[self.yaw_deg]
        return c * vx - s * vy, s * vx + c * vy

    def body_to_array(self, fwd: float, right: float) -> tuple[float, float]:
        """Inverse of :meth:`array_to_body`."""
        c, s = _COS_SIN[self.yaw_deg]
        vx, vy = c * fwd + s * right, -s * fwd + c * right
        return vx, (-vy if self.flip else vy)


_COS_SIN = {0: (1, 0), 90: (0, 1), 180: (-1, 0), 270: (0, -1)}


class FlowLimits(BaseModel):
    """What counts as a usable sample; anything outside is sent as quality 0."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    min_distance_m: float = Field(default=0.1, ge=0.0, le=10, description="radar min range, m")
    max_distance_m: float = Field(default=10.0, gt=0.0, le=600, description="radar max range, m")
    max_speed_m_s: float = Field(default=5.0, gt=0, le=50, description="|v| above this: bad")
    max_flow_rad_s: float = Field(
        default=8.0, gt=0, le=50, description="|v|/r above this: bad (SENS_FLOW_MAXR)"
    )
    covariance_cm2: int = Field(default=255, ge=0, le=255, description="255 = unknown")
    fov_rad: float = Field(default=2.0, ge=0, le=math.pi, description="radar field of view")

    @model_validator(mode="after")
    def _order(self) -> FlowLimits:
        if not self.min_distance_m < self.max_distance_m:
            raise ValueError(
                f"min_distance_m {self.min_distance_m:g} must be below "
                f"max_distance_m {self.max_distance_m:g}"
            )
        return self


@dataclass(frozen=True)
class FlowSample:
    """What is sent for one update (body frame; also logged and shown by the ground station)."""

    t_us: int
    integrated_x: float
    integrated_y: float
    integration_us: int
    quality: int
    distance_m: float
    distance_valid: bool
    reason: str  # "" when valid, else why quality was forced to 0


def flow_sample(
    t_us: int,
    vx: float,
    vy: float,
    altitude_m: float,
    quality: int | float,
    integration_us: int | float,
    mount: FlowMount,
    limits: FlowLimits,
) -> FlowSample:
    """Convert one array-frame estimate to what OPTICAL_FLOW_RAD carries (see module doc)."""
    r = float(altitude_m)
    r_ok = math.isfinite(r) and limits.min_distance_m <= r <= limits.max_distance_m
    reason = ""
    q = float(quality)
    dt_us = float(integration_us)
    if not r_ok:
        reason = f"altitude {r!r} m outside [{limits.min_distance_m}, {limits.max_distance_m}]"
    elif not (math.isfinite(dt_us) and 0 < dt_us < 1_000_000):
        reason = f"integration_us {integration_us!r} outside (0, 1e6)"
    elif not (math.isfinite(vx) and math.isfinite(vy)):
        reason = f"velocity ({vx!r}, {vy!r}) not finite"
    elif math.hypot(vx, vy) > limits.max_speed_m_s:
        reason = f"speed {math.hypot(vx, vy):.2f} m/s above {limits.max_speed_m_s} m/s"
    elif math.hypot(vx, vy) / r > limits.max_flow_rad_s:
        reason = f"flow {math.hypot(vx, vy) / r:.2f} rad/s above {limits.max_flow_rad_s} rad/s"
    elif not (math.isfinite(q) and 0 <= q <= 255):
        reason = f"quality {quality!r} outside [0, 255]"
    if reason:
        dt_int = int(dt_us) if math.isfinite(dt_us) and 0 < dt_us < 1_000_000 else 0
        return FlowSample(t_us, 0.0, 0.0, dt_int, 0, r if r_ok else -1.0, r_ok, reason)
    fwd, right = mount.array_to_body(float(vx), float(vy))
    dt = int(round(dt_us)) * 1e-6
    return FlowSample(
        t_us, -right * dt / r, fwd * dt / r, int(round(dt_us)), int(round(q)), r, True, ""
    )


def encode_flow(encoder: Any, s: FlowSample, limits: FlowLimits) -> tuple[Message, Message]:
    """The OPTICAL_FLOW_RAD and DISTANCE_SENSOR messages for one sample."""
    flow = encoder.optical_flow_rad_encode(
        s.t_us & 0xFFFFFFFFFFFFFFFF,
        0,
        s.integration_us,
        s.integrated_x,
        s.integrated_y,
        0.0,
        0.0,
        0.0,
        0,
        s.quality,
        0,
        s.distance_m if s.distance_valid else -1.0,
    )
    min_cm = int(round(limits.min_distance_m * 100))
    max_cm = min(int(round(limits.max_distance_m * 100)), 65534)
    if s.distance_valid:
        cur_cm = min(max(int(round(s.distance_m * 100)), min_cm), max_cm)
        signal = 0  # unknown -> PX4 treats as OK
    else:
        cur_cm, signal = max_cm + 1, 1  # out of range + invalid
    dist = encoder.distance_sensor_encode(
        (s.t_us // 1000) & 0xFFFFFFFF,
        min_cm,
        max_cm,
        cur_cm,
        px4.DISTANCE_SENSOR_RADAR,
        0,
        px4.ORIENTATION_PITCH_270_DOWN,
        limits.covariance_cm2,
        limits.fov_rad,
        limits.fov_rad,
        [0.0, 0.0, 0.0, 0.0],
        signal,
    )
    return flow, dist


class FlowSender:
    """Sends flow + range to PX4 once per downward update (thread-safe)."""

    def __init__(
        self,
        link: MavLink,
        rate_hz: float,
        mount: FlowMount | None = None,
        limits: FlowLimits | None = None,
        clock: Clock | None = None,
        stale_periods: float = 2.5,
    ) -> None:
        if not (math.isfinite(rate_hz) and 1.0 <= rate_hz <= 100.0):
            raise ValueError(f"flow rate {rate_hz!r} Hz: must be within [1, 100]")
        self.link = link
        self.rate_hz = rate_hz
        self.mount = mount or FlowMount()
        self.limits = limits or FlowLimits()
        self.clock = clock or link.clock
        self.stale_periods = stale_periods
        self.last: FlowSample | None = None
        self.last_update_at = -math.inf  # clock time of the last runtime call
        self.last_good_at = -math.inf  # clock time of the last quality > 0 sample
        self.sent = 0
        # called with each sent range (m; None when invalid): the ground estimate of Telemetry
        self.on_range: Callable[[float | None], None] | None = None
        self.range_hold_s = 0.0  # each DISTANCE_SENSOR goes out this long after its flow, s
        self._held: deque[tuple[float, Message]] = deque()  # (due clock time, message)
        self._wake = threading.Event()
        self._lock = threading.Lock()
        self._keeper = Background("flow-keepalive", self._keepalive, clock=self.clock)
        self._stop = self._keeper.stopping

    def send(
        self,
        t_us: int,
        vx: float,
        vy: float,
        altitude_m: float,
        quality: int | float,
        integration_us: int | float,
    ) -> FlowSample:
        """Convert and send one update (array frame in, body-frame PX4 messages out)."""
        s = flow_sample(
            t_us, vx, vy, altitude_m, quality, integration_us, self.mount, self.limits
        )
        with self._lock:
            self.last_update_at = self.clock.now()
            if s.quality > 0:
                self.last_good_at = self.last_update_at
            self._emit(s)
        return s

    @property
    def stale_s(self) -> float:
        """Silence (s) after which the radar stream counts as lost (follows ``rate_hz``)."""
        return self.stale_periods / self.rate_hz

    @property
    def stream_stale(self) -> bool:
        """True when the runtime has not called :meth:`send` for ``stale_periods`` periods."""
        return self.clock.now() - self.last_update_at > self.stale_s

    def start_keepalive(self) -> FlowSender:
        """Keep sending quality-0 flow at ``rate_hz`` whenever the radar stream is stale."""
        self._keeper.start()
        return self

    def stop(self) -> None:
        self._stop.set()  # before the wake, so the woken loop sees it
        self._wake.set()
        self._keeper.stop()
        with self._lock:  # what is still held goes out now rather than never
            while self._held:
                self.link.send(self._held.popleft()[1])

    def _emit(self, s: FlowSample) -> None:
        flow, dist = encode_flow(self.link.encoder, s, self.limits)
        self.link.send(flow)
        if self.range_hold_s > 0.0 and self._keeper.running:
            self._held.append((self.clock.now() + self.range_hold_s, dist))
            self._wake.set()
        else:
            self.link.send(dist)
        self.last = s
        self.sent += 1
        if self.on_range is not None:
            self.on_range(s.distance_m if s.distance_valid else None)

    def _keepalive(self) -> None:
        check = self.clock.now() + 1.0 / self.rate_hz  # next stale check
        while not self._stop.is_set():
            self._wake.clear()
            with self._lock:
                due = self._held[0][0] if self._held else math.inf
            self.clock.wait(self._wake, max(0.0, min(check, due) - self.clock.now()))
            now = self.clock.now()
            with self._lock:
                while self._held and self._held[0][0] <= now:
                    self.link.send(self._held.popleft()[1])
                if now < check or self._stop.is_set():
                    continue
                period = 1.0 / self.rate_hz
                check = now + period
                if not self.stream_stale:
                    continue
                t_us = int(now * 1e6)
                s = FlowSample(t_us, 0.0, 0.0, int(1e6 * period), 0, -1.0, False,
                               "radar stream lost")
                self._emit(s)

"""The MAVLink connection to PX4, as an onboard computer.

:class:`MavLink` owns one pymavlink connection (serial ``/dev/ttyTHS1,921600``, ``udpin:``,
``udpout:`` ... any pymavlink connection string) and one I/O thread that reads, dispatches
every message to subscribers, sends our HEARTBEAT at ``heartbeat_hz`` (type 18
ONBOARD_CONTROLLER, autopilot 8, MAVLink 2) and watches PX4's heartbeat: the link is *up*
while a vehicle heartbeat is younger than ``px4_timeout_s``. Other threads send through
:meth:`MavLink.send` (one lock; pymavlink objects are not thread-safe).

Commands go out as COMMAND_LONG to PX4's system/component with COMMAND_ACK handling:
:meth:`MavLink.command` retries (``confirmation`` incremented) until an ACK arrives or the
retries run out and returns a :class:`CommandResult`; ``check=True`` raises
:class:`CommandFailed` naming the command and PX4's result code instead.

Build outgoing messages with :attr:`MavLink.encoder` (``link.encoder.heartbeat_encode(...)``):
a pymavlink ``MAVLink`` object used only for encoding, safe to share.

MAVLink 2 signing (optional, ``signing_key_file``): every message we send carries a signature
made with the 32-byte shared secret, and a message from PX4 without a valid signature is
dropped (counted in :attr:`MavLink.signature_rejects`) unless its type is listed in
``accept_unsigned``. PX4 must hold the same key (``docs/flight.md``, "MAVLink signing").
"""

from __future__ import annotations

import math
import stat
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from pydantic import BaseModel, ConfigDict, Field, field_validator
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from onboard_agent.background import Background
from onboard_agent.errors import UserError
from onboard_agent.flight import px4
from onboard_agent.flight.clock import Clock, WallClock

Message = Any  # a pymavlink MAVLink_message (untyped library)
SIGNING_EPOCH = 1420070400.0  # MAVLink signature timestamps count from 2015-01-01 (Unix s)
Handler = Callable[[Message], None]


class LinkConfig(BaseModel):
    """Where PX4 is and who we are on the link."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    connection: str = Field(
        default="udpin:127.0.0.1:14540",
        min_length=1,
        description="pymavlink connection string (SITL: udpin:0.0.0.0:14540; serial: /dev/ttyTHS1)",
    )
    baud: int = Field(default=921600, ge=9600, le=12_000_000, description="serial baud rate")
    source_system: int = Field(default=1, ge=1, le=255, description="our sysid (= PX4's)")
    source_component: int = Field(
        default=px4.COMP_ID_ONBOARD_COMPUTER, ge=2, le=255, description="our compid (not 1)"
    )
    heartbeat_hz: float = Field(default=1.0, gt=0, le=10, description="our HEARTBEAT rate, Hz")
    px4_timeout_s: float = Field(
        default=3.0, gt=0, le=60, description="PX4 heartbeat age that means link down, s"
    )
    command_timeout_s: float = Field(
        default=1.0, gt=0, le=30, description="wait for one COMMAND_ACK, s"
    )
    command_retries: int = Field(default=3, ge=1, le=10, description="COMMAND_LONG attempts")
    signing_key_file: Path | None = Field(
        default=None,
        description="MAVLink 2 signing: file holding the 32-byte key as 64 hex digits, mode "
        "0600 (batmobility px4 signing-key); None = unsigned",
    )
    signing_link_id: int = Field(default=1, ge=0, le=255, description="our signature link id")
    accept_unsigned: list[str] = Field(
        default_factory=list,
        description="with signing: message types PX4 may still send unsigned (e.g. RADIO_STATUS)",
    )

    @field_validator("accept_unsigned")
    @classmethod
    def _known(cls, names: list[str]) -> list[str]:
        for n in names:
            if not hasattr(mavlink2, f"MAVLINK_MSG_ID_{n}"):
                raise ValueError(f"{n!r} is not a MAVLink message name (e.g. RADIO_STATUS)")
        return names


def load_signing_key(path: Path) -> bytes:
    """The 32-byte key in ``path`` (64 hex digits); a file others can read is refused."""
    try:
        st = path.stat()
        text = path.read_text(encoding="ascii").strip() if stat.S_ISREG(st.st_mode) else ""
    except (OSError, UnicodeDecodeError) as exc:
        raise UserError(f"mavlink.signing_key_file {path}: cannot read ({exc})") from None
    if st.st_mode & 0o077:
        raise UserError(
            f"mavlink.signing_key_file {path}: mode {stat.S_IMODE(st.st_mode):04o} lets other "
            f"users read the key; chmod 600 {path}"
        )
    try:
        key = bytes.fromhex(text)
    except ValueError:
        key = b""
    if len(key) != 32:
        raise UserError(f"mavlink.signing_key_file {path}: must hold 64 hex digits (32 bytes)")
    return key


@dataclass(frozen=True)
class CommandResult:
    """A COMMAND_ACK (or the lack of one): ``result`` is MAV_RESULT, -1 when no ACK came."""

    command: int
    result: int
    attempts: int

    @property
    def accepted(self) -> bool:
        return self.result == px4.RESULT_ACCEPTED

    @property
    def result_name(self) -> str:
        if self.result < 0:
            return "NO_ACK"
        return px4.RESULT_NAMES.get(self.result, f"RESULT{self.result}")


class CommandFailed(UserError):
    """PX4 refused a command or never acknowledged it."""

    def __init__(self, what: str, result: CommandResult, reason: str = "") -> None:
        self.result = result
        why = f": {reason}" if reason else ""
        super().__init__(
            f"{what} (MAV_CMD {result.command}) -> {result.result_name} after "
            f"{result.attempts} attempt(s){why}"
        )


class MavLink:
    """One MAVLink connection to PX4 with heartbeat, link watch and acknowledged commands."""

    def __init__(self, config: LinkConfig | None = None, clock: Clock | None = None,
                 connect: Callable[[LinkConfig], Any] | None = None) -> None:
        self.config = config or LinkConfig()
        self.clock = clock or WallClock()
        # opens the pymavlink connection; None: ``config.connection`` (a simulator passes
        # one of its own, e.g. an in-memory link: onboard_agent.sim.px4.wire)
        self._connect = connect
        self.encoder = mavlink2.MAVLink(
            None, srcSystem=self.config.source_system, srcComponent=self.config.source_component
        )
        self._conn: Any = None
        self._lock = threading.Lock()
        self._handlers: list[Handler] = []
        self._link_handlers: list[Callable[[bool], None]] = []
        self._acks: dict[int, Message] = {}
        self._ack_cv = threading.Condition()
        self._io = Background("mavlink-io", self._run, clock=self.clock)
        self._stop = self._io.stopping
        self.target_system = 0
        self.target_component = 0
        self._last_px4_heartbeat = -math.inf
        self._up = False

    # ---- lifecycle ----------------------------------------------------------------------
    def start(self) -> MavLink:
        """Open the connection and start the I/O thread."""
        if self._io.running:
            return self
        if mavutil.mavlink.WIRE_PROTOCOL_VERSION != "2.0":
            mavutil.set_dialect(mavutil.current_dialect)
        try:
            if self._connect is not None:
                self._conn = self._connect(self.config)
            else:
                self._conn = mavutil.mavlink_connection(
                    self.config.connection,
                    baud=self.config.baud,
                    source_system=self.config.source_system,
                    source_component=self.config.source_component,
                    autoreconnect=True,
                )
        except (OSError, ValueError) as exc:
            raise UserError(
                f"link.connection {self.config.connection!r}: cannot open ({exc})"
            ) from None
        if self.config.signing_key_file is not None:
            self._sign(load_signing_key(self.config.signing_key_file))
        self._io.start()
        return self

    def _sign(self, key: bytes) -> None:
        allowed = {getattr(mavlink2, f"MAVLINK_MSG_ID_{n}") for n in self.config.accept_unsigned}
        self._conn.setup_signing(
            key,
            sign_outgoing=True,
            allow_unsigned_callback=lambda _mav, msg_id: msg_id in allowed,
            link_id=self.config.signing_link_id,
        )

    @property
    def signature_rejects(self) -> int:
        """Messages dropped for a missing or wrong signature (0 without signing)."""
        conn = self._conn
        if conn is None or conn.mav.signing.secret_key is None:
            return 0
        return int(conn.mav.signing.reject_count)

    def close(self) -> None:
        """Stop the I/O thread and close the connection."""
        self._io.stop()
        if self._conn is not None:
            with self._lock:
                self._conn.close()
            self._conn = None

    def __enter__(self) -> MavLink:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- state --------------------------------------------------------------------------
    @property
    def up(self) -> bool:
        """True while PX4's heartbeat is younger than ``px4_timeout_s``."""
        return self.clock.now() - self._last_px4_heartbeat < self.config.px4_timeout_s

    @property
    def heartbeat_age_s(self) -> float:
        return self.clock.now() - self._last_px4_heartbeat

    def subscribe(self, handler: Handler) -> None:
        """Call ``handler(msg)`` (on the I/O thread) for every message from PX4's system."""
        self._handlers.append(handler)

    def on_link_change(self, handler: Callable[[bool], None]) -> None:
        """Call ``handler(up)`` when the PX4 link comes up or goes down."""
        self._link_handlers.append(handler)

    def wait_up(self, timeout_s: float) -> bool:
        """Wait (clock time) until PX4's heartbeat has been seen; True when it has."""
        end = self.clock.now() + timeout_s
        while self.clock.now() < end:
            if self.up:
                return True
            self.clock.sleep(0.02)
        return self.up

    # ---- sending ------------------------------------------------------------------------
    def send(self, msg: Message) -> bool:
        """Send one encoded message; False (nothing sent) when the connection is closed."""
        with self._lock:
            if self._conn is None:
                return False
            self._conn.mav.send(msg)
            return True

    def command(
        self,
        command: int,
        params: tuple[float, ...] = (),
        *,
        what: str = "",
        check: bool = False,
        timeout_s: float | None = None,
        retries: int | None = None,
    ) -> CommandResult:
        """Send COMMAND_LONG(command, params) and wait for its COMMAND_ACK, with retries."""
        p = [float(x) for x in params] + [0.0] * (7 - len(params))
        if len(p) != 7 or not all(math.isfinite(x) for x in p):
            raise UserError(f"command {command}: params {params!r} must be up to 7 finite numbers")
        if self.target_system == 0:  # PX4 not heard yet: it would answer FAILED
            res = CommandResult(command, -1, 0)
            if check:
                raise CommandFailed(what or f"command {command}", res, "no PX4 heartbeat yet")
            return res
        timeout = self.config.command_timeout_s if timeout_s is None else timeout_s
        tries = self.config.command_retries if retries is None else retries
        result = -1
        attempt = 0
        for attempt in range(1, tries + 1):
            with self._ack_cv:
                self._acks.pop(command, None)
            msg = self.encoder.command_long_encode(
                self.target_system, self.target_component, command, attempt - 1, *p
            )
            self.send(msg)
            ack = self._wait_ack(command, timeout)
            if ack is None:
                continue
            result = int(ack.result)
            if result != 5:  # IN_PROGRESS keeps waiting inside _wait_ack
                break
        res = CommandResult(command, result, attempt)
        if check and not res.accepted:
            raise CommandFailed(what or f"command {command}", res)
        return res

    def provision_signing(self, key: bytes) -> bool:
        """Send SETUP_SIGNING with ``key`` to PX4 (unsigned: do it over USB, disarmed) and
        sign from now on; False when PX4 has not been heard yet."""
        if self.target_system == 0:
            return False
        stamp = int((time.time() - SIGNING_EPOCH) * 1e5)  # 10 us units since 2015-01-01
        msg = self.encoder.setup_signing_encode(
            self.target_system, self.target_component, list(key), stamp
        )
        with self._lock:  # nothing unsigned may follow the key
            if self._conn is None:
                return False
            self._conn.mav.send(msg)
            self._sign(key)
        return True

    def set_message_interval(self, msg_id: int, rate_hz: float) -> CommandResult:
        """MAV_CMD_SET_MESSAGE_INTERVAL: ask PX4 to stream ``msg_id`` at ``rate_hz``."""
        if not (math.isfinite(rate_hz) and 0 < rate_hz <= 1000):
            raise UserError(f"message rate {rate_hz!r} Hz for id {msg_id}: must be in (0, 1000]")
        return self.command(
            px4.CMD_SET_MESSAGE_INTERVAL, (msg_id, 1e6 / rate_hz), what=f"rate of msg {msg_id}"
        )

    # ---- internals ----------------------------------------------------------------------
    def _wait_ack(self, command: int, timeout_s: float) -> Message | None:
        end = self.clock.now() + timeout_s
        with self._ack_cv:
            while True:
                ack = self._acks.get(command)
                if ack is not None and int(ack.result) != 5:
                    return ack
                left = end - self.clock.now()
                if left <= 0:
                    return None
                self.clock.wait_cv(self._ack_cv, min(left, 0.05))

    def _heartbeat(self) -> None:
        self.send(
            self.encoder.heartbeat_encode(
                px4.MAV_TYPE_ONBOARD_CONTROLLER, px4.MAV_AUTOPILOT_INVALID, 0, 0, px4.STATE_ACTIVE
            )
        )

    def _run(self) -> None:
        period = 1.0 / self.config.heartbeat_hz
        next_hb = self.clock.now()
        while not self._stop.is_set():
            now = self.clock.now()
            if now >= next_hb:
                self._heartbeat()
                next_hb = now + period
            conn = self._conn
            if conn is None:
                break
            try:
                conn.select(0.005)
                while True:
                    with self._lock:
                        msg = conn.recv_msg()
                    if msg is None:
                        break
                    self._dispatch(msg)
            except (OSError, ValueError):
                self.clock.sleep(0.01)
            up = self.up
            if up != self._up:
                self._up = up
                for h in list(self._link_handlers):
                    h(up)

    def _dispatch(self, msg: Message) -> None:
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            return
        src = msg.get_srcSystem()
        if mtype == "HEARTBEAT":
            is_vehicle = msg.autopilot != px4.MAV_AUTOPILOT_INVALID and msg.type not in (6, 18, 26)
            if not is_vehicle:
                return
            if self.target_system == 0:
                self.target_system = src
                self.target_component = msg.get_srcComponent()
            if src == self.target_system:
                self._last_px4_heartbeat = self.clock.now()
        if src != self.target_system:
            return
        if mtype == "COMMAND_ACK":
            target = getattr(msg, "target_system", 0)
            if target in (0, self.config.source_system):
                with self._ack_cv:
                    self._acks[int(msg.command)] = msg
                    self._ack_cv.notify_all()
        for h in list(self._handlers):
            h(msg)

"""A TI mmWave SDK demo CLI stand-in on a pseudo-terminal.

It behaves like the xwr68xx / xwr18xx demo's CLI UART (docs/radar-io.md, Hardware stand-ins):
echoes every line, answers ``Done`` / ``Error -1`` / ``'<cmd>' is not recognized as a CLI
command`` / ``Skipped`` and prints the ``mmwDemo:/>`` prompt, with device newlines ``\\n\\r``.
Ordering rules are enforced (profileCfg needs dfeDataOutputMode 1 first, chirpCfg needs its
profile); ``sensorStart`` builds the configuration and refuses one that breaks the board's
limits (printing the reason first), as the firmware does when it programs the front end.
On a successful start with raw LVDS streaming enabled it calls ``on_start(radar)``, which is
how the DCA1000 emulator learns that LVDS data flows; ``sensorStop`` calls ``on_stop``.
"""

from __future__ import annotations

import os
import select
import tty
from collections.abc import Callable

from onboard_agent.background import Background
from onboard_agent.errors import ConfigError
from onboard_agent.radar.cfg import (
    ARG_COUNTS,
    parse_cfg,
    radar_config_from_cfg,
    raw_streaming_problems,
)
from onboard_agent.radar.chirp import RadarConfig
from onboard_agent.radar.sensor import PROMPT

NL = "\n\r"
FIRST_START_ONLY = ("channelCfg", "adcCfg", "lowPower")  # applied once; changing them asserts


class SensorEmulator:
    """The radar's CLI port on a pty; :attr:`port` is the device path to open."""

    def __init__(
        self,
        board: str,
        on_start: Callable[[RadarConfig], None] | None = None,
        on_stop: Callable[[], None] | None = None,
        silent: bool = False,
    ) -> None:
        self.board = board
        self.on_start = on_start
        self.on_stop = on_stop
        self.silent = silent
        self.lines: list[str] = []  # the stored configuration
        self.received: list[str] = []
        self.running = False
        self.configured = False
        self.radar: RadarConfig | None = None
        self._lvds = False
        self._applied: dict[str, str] = {}
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self._server = Background("sensor-emu", self._serve, join_timeout_s=None)
        self._stop = self._server.stopping

    def start(self) -> SensorEmulator:
        self._server.start()
        return self

    def close(self) -> None:
        self._server.stop()
        os.close(self._master)
        os.close(self._slave)

    def __enter__(self) -> SensorEmulator:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _write(self, text: str) -> None:
        os.write(self._master, text.encode("ascii"))

    def _serve(self) -> None:
        buf = b""
        while not self._stop.is_set():
            ready, _, _ = select.select([self._master], [], [], 0.05)
            if not ready:
                continue
            try:
                chunk = os.read(self._master, 4096)
            except OSError:
                return
            buf += chunk
            while True:
                cut = min((i for i in (buf.find(b"\n"), buf.find(b"\r")) if i >= 0), default=-1)
                if cut < 0:
                    break
                line, buf = buf[:cut].decode("ascii", errors="replace"), buf[cut + 1 :]
                if self.silent:
                    continue
                reply = self.handle(line.strip())
                if reply is not None:
                    self._write(line + NL + "".join(r + NL for r in reply) + PROMPT)

    # ---- the demo's command handling -----------------------------------------------------
    def handle(self, line: str) -> list[str] | None:
        """Output lines for one input line (None: ignored, as the device ignores blanks)."""
        if not line:
            return None
        self.received.append(line)
        if line.startswith("%"):
            return ["Skipped"]
        cmd, *args = line.split()
        if cmd not in ARG_COUNTS:
            return [f"'{cmd}' is not recognized as a CLI command"]
        want = ARG_COUNTS[cmd]
        lo, hi = (want, want) if isinstance(want, int) else want
        if not lo <= len(args) <= hi:
            return [f"Error: Invalid usage of the CLI command {cmd}", "Error -1"]
        if cmd == "sensorStop":
            if not self.running:
                return ["Ignored: Sensor is already stopped", "Done"]
            self.running = False
            if self.on_stop is not None:
                self.on_stop()
            return ["Done"]
        if cmd == "sensorStart":
            return self._sensor_start(args)
        if cmd == "flushCfg":
            if self.running:
                return ["Error -1"]
            self.lines = []
            self.configured = False
            return ["Done"]
        if cmd == "profileCfg" and not any(
            ln.split()[0] == "dfeDataOutputMode" and ln.split()[1] in ("1", "3")
            for ln in self.lines
        ):
            return ["Error -1"]
        if cmd == "chirpCfg" and not any(
            ln.split()[0] == "profileCfg" and ln.split()[1] == args[2] for ln in self.lines
        ):
            return ["Error -1"]
        if cmd in FIRST_START_ONLY:
            if self.running:
                return ["Error -1"]
            applied = self._applied.get(cmd)
            if applied is not None and applied.split() != line.split():
                return [f"Error: {cmd} differs from the one applied at the first sensorStart "
                        "(the device needs a reboot)", "Error -1"]
        self.lines.append(line)
        return ["Done"]

    def _sensor_start(self, args: list[str]) -> list[str]:
        if args and args != ["0"]:
            return ["Error -1"]
        if self.running:
            return ["Ignored: Sensor is already started", "Done"]
        if args == ["0"]:
            if not self.configured or self.radar is None:
                return ["Error: sensorStart 0 needs a configured sensor", "Error -1"]
            radar = self.radar
        else:
            text = "\n".join(self.lines) + "\n"
            try:
                cfg = parse_cfg(text, "device")
                radar = radar_config_from_cfg(cfg, self.board)
            except ConfigError as exc:
                return [f"Error: {p}" for p in exc.problems] + ["Error -1"]
            problems = radar.problems()
            if problems:
                return [f"Error: {p}" for p in problems] + ["Error -1"]
            self.radar = radar
            self.configured = True
            if not self._applied:
                self._applied = {
                    ln.split()[0]: ln for ln in self.lines if ln.split()[0] in FIRST_START_ONLY
                }
            self._lvds = not raw_streaming_problems(cfg)
        self.running = True
        if self.on_start is not None and self._lvds:
            self.on_start(radar)
        return ["Done"]

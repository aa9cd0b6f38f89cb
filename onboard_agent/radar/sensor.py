"""TI mmWave SDK demo CLI over the radar's serial port (docs/radar-io.md).

The device echoes each line, may print information lines, then answers ``Done`` (success),
``Error <code>``, ``'<cmd>' is not recognized as a CLI command`` or ``Skipped`` (comments),
followed by the ``mmwDemo:/>`` prompt. :class:`SensorCli` sends one line, waits for its
answer, and only then sends the next; a missing answer is retried, an ``Error`` stops the
configuration with the failing line in the message.
"""

from __future__ import annotations

import re
import time
from dataclasses import dataclass, field
from typing import Any

import serial

from onboard_agent.errors import UserError

CLI_BAUD = 115200
PROMPT = "mmwDemo:/>"


class SensorError(UserError):
    """The radar refused a command, did not answer, or its port is absent."""


@dataclass(frozen=True)
class Reply:
    """The device's answer to one line: ``status`` is done, error, unknown or skipped."""

    line: str
    status: str
    text: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return self.status in ("done", "skipped")


def classify(line: str) -> str | None:
    """Terminal status of a device output line, or None for echo / information."""
    s = line.strip()
    if s == "Done":
        return "done"
    if re.fullmatch(r"Error\s*-?\d*", s):
        return "error"
    if s.endswith("is not recognized as a CLI command"):
        return "unknown"
    if s == "Skipped":
        return "skipped"
    return None


def cfg_commands(text: str) -> list[tuple[int, str]]:
    """(line number, command) for every line the device must see: no blanks, no comments."""
    out = []
    for no, raw in enumerate(text.splitlines(), start=1):
        s = raw.strip()
        if s and not s.startswith("%"):
            out.append((no, s))
    return out


class SensorCli:
    """The radar's CLI UART. ``timeout_s`` per answer; ``retries`` resends on silence."""

    def __init__(
        self,
        port: str,
        baud: int = CLI_BAUD,
        timeout_s: float = 2.0,
        retries: int = 1,
        serial_kwargs: dict[str, Any] | None = None,
    ) -> None:
        self.port = port
        self.timeout_s = timeout_s
        self.retries = retries
        try:
            self._ser = serial.serial_for_url(
                port, baudrate=baud, timeout=0.05, **(serial_kwargs or {})
            )
        except (serial.SerialException, OSError, ValueError) as exc:
            raise SensorError(
                f"radar CLI port {port!r} cannot be opened: {exc} (is the radar plugged in, "
                "and is this the CLI/'Enhanced' port, not the data port?)"
            ) from None
        self._buf = ""
        self.log: list[Reply] = []

    def close(self) -> None:
        self._ser.close()

    def __enter__(self) -> SensorCli:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _read_lines(self, deadline: float) -> list[str] | None:
        """Complete lines received before ``deadline``; None when nothing arrived in time."""
        while time.monotonic() < deadline:
            try:
                chunk = self._ser.read(self._ser.in_waiting or 1)
            except (serial.SerialException, OSError) as exc:
                raise SensorError(f"radar CLI port {self.port!r} failed: {exc}") from None
            if not chunk:
                continue
            self._buf += chunk.decode("ascii", errors="replace")
            parts = self._buf.replace("\r", "\n").split("\n")
            self._buf = parts[-1]
            lines = [p for p in parts[:-1] if p.strip()]
            if lines:
                return lines
        return None

    def send(self, line: str) -> Reply:
        """Send one command and wait for its terminal answer."""
        if len(line) >= 255:
            raise SensorError(f"CLI line of {len(line)} characters exceeds the 254 the radar takes")
        info: list[str] = []
        for _ in range(self.retries + 1):
            self._ser.reset_input_buffer()
            self._buf = ""
            try:
                self._ser.write((line + "\n").encode("ascii"))
            except (serial.SerialException, OSError) as exc:
                raise SensorError(f"radar CLI port {self.port!r} failed: {exc}") from None
            deadline = time.monotonic() + self.timeout_s
            while (lines := self._read_lines(deadline)) is not None:
                for text in lines:
                    text = text.replace(PROMPT, "").strip()
                    if not text or text == line:
                        continue
                    status = classify(text)
                    if status is None:
                        info.append(text)
                        continue
                    reply = Reply(line, status, [*info, text])
                    self.log.append(reply)
                    return reply
        raise SensorError(
            f"radar on {self.port!r} did not answer {line.split()[0]!r} within "
            f"{self.timeout_s:g} s ({self.retries + 1} tries)"
        )

    def check(self, line: str, where: str = "") -> Reply:
        reply = self.send(line)
        if not reply.ok:
            at = f"{where}: " if where else ""
            raise SensorError(f"{at}radar refused {line!r}: {' / '.join(reply.text)}")
        return reply

    def configure(self, cfg_text: str, source: str = "cfg", start: bool = True) -> None:
        """Send a whole .cfg line by line; ``sensorStart`` lines are sent only if ``start``."""
        for no, line in cfg_commands(cfg_text):
            if line.split()[0] == "sensorStart" and not start:
                continue
            self.check(line, f"{source} line {no}")

    def stop(self) -> None:
        self.check("sensorStop")

    def start(self, reconfigure: bool = True) -> None:
        """``sensorStart`` (full), or ``sensorStart 0`` to restart without reconfiguring."""
        self.check("sensorStart" if reconfigure else "sensorStart 0")

    def reconfigure(self, cfg_text: str, source: str = "cfg") -> None:
        """Stop the sensor, send a new .cfg (its own sensorStop / flushCfg included) and start.

        channelCfg, adcCfg and lowPower must stay as they were at the first start (the
        firmware applies them once); the radar refuses a change with an Error.
        """
        self.stop()
        self.configure(cfg_text, source)

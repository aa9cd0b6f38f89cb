"""Helpers shared by several test folders: waiting for a condition, free loopback ports,
running the ``batmobility`` command as a user does, shipped profiles loaded once."""

from __future__ import annotations

import socket
import subprocess
import sys
import time
from collections.abc import Callable
from functools import cache

from onboard_agent.radar.profile import Profile, available_profiles, load_profile

PROFILES = available_profiles()


def wait_for(cond: Callable[[], object], timeout: float = 8.0, what: str = "condition",
             poll_s: float = 0.02) -> None:
    """Poll ``cond`` until it is true; AssertionError naming ``what`` after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while not cond():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what}")
        time.sleep(poll_s)


def free_port(kind: socket.SocketKind = socket.SOCK_STREAM) -> int:
    """A free loopback port (TCP by default, ``socket.SOCK_DGRAM`` for UDP)."""
    with socket.socket(socket.AF_INET, kind) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def run_cli(*args: str, timeout: float = 60) -> subprocess.CompletedProcess[str]:
    """``python -m batmobility ARGS`` in a child process, output captured as text."""
    return subprocess.run([sys.executable, "-m", "batmobility", *args], capture_output=True,
                          text=True, timeout=timeout)


@cache
def profile(name: str) -> Profile:
    """A shipped profile, validated once per test session."""
    return load_profile(name)

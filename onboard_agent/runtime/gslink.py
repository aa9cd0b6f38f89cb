"""The agent's side of the ground-station link (protocol: :mod:`onboard_agent.protocol`).

:class:`GroundStationLink` connects OUT to the station's agent WebSocket, says
:class:`~onboard_agent.protocol.Hello`, and then streams telemetry and answers
commands. It runs on its own thread with its own asyncio loop, so nothing the flight-critical
pipeline does ever waits on the network:

- :meth:`GroundStationLink.send` only appends to a bounded queue (a few microseconds, never
  blocks). When the queue is full the OLDEST item is dropped and counted: a slow link loses
  old telemetry, never delays new telemetry or the caller. Telemetry queued while the link is
  down is discarded (and counted) on reconnect, since it is stale by then.
- Commands are validated, then handed one at a time, in arrival order, to the ``handler``
  callback on a worker thread; the :class:`~onboard_agent.protocol.Ack` it returns is
  sent back ahead of queued telemetry. A handler that raises produces a failure ack with the
  exception text; a command that does not parse is refused with the parse error when its id
  can be read, and counted either way.
- Lost connections are retried with exponential backoff and jitter
  (``backoff_min_s`` .. ``backoff_max_s``), reset by each accepted hello.

Pass immutable telemetry (the protocol models are frozen; give a :class:`Heatmap` an array
the caller no longer writes to): items are encoded on the link thread.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import random
import re
import threading
import time
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

from pydantic import BaseModel
from websockets.asyncio.client import ClientConnection, connect
from websockets.exceptions import WebSocketException

from onboard_agent.background import Background
from onboard_agent.heatmap_frame import MAX_HEATMAP_SIDE, Heatmap
from onboard_agent.protocol import (
    COMMAND_ID_PATTERN,
    MAX_TEXT_BYTES,
    PROTOCOL_VERSION,
    Ack,
    Command,
    Hello,
    ProtocolError,
    Reject,
    Welcome,
    encode,
    parse_station_message,
)

log = logging.getLogger(__name__)

CommandHandler = Callable[[Command], Ack]
"""Called on the link's worker thread for each command; returns the ack to send."""

COUNTERS = ("sent", "dropped", "connects", "rejected", "commands", "malformed", "handler_errors")


class _RejectedError(Exception):
    """The station refused the hello."""


class GroundStationLink:
    """WebSocket client that keeps one vehicle connected to a ground station.

    ``url`` is the station's agent endpoint, e.g. ``ws://127.0.0.1:8000/api/agent``;
    ``token`` is the station's agent token. ``queue_size`` bounds the telemetry queue (items).
    """

    def __init__(
        self,
        url: str,
        vehicle_id: str,
        token: str,
        handler: CommandHandler,
        *,
        profile: str | None = None,
        profiles: Sequence[str] = (),
        agent_version: str = "",
        queue_size: int = 256,
        backoff_min_s: float = 0.2,
        backoff_max_s: float = 5.0,
        hello_timeout_s: float = 5.0,
    ) -> None:
        if queue_size < 1:
            raise ValueError(f"queue_size: {queue_size} must be >= 1")
        if not 0 < backoff_min_s <= backoff_max_s:
            raise ValueError(
                f"backoff: need 0 < backoff_min_s ({backoff_min_s}) <= backoff_max_s "
                f"({backoff_max_s})"
            )
        self.url = url
        self.hello = Hello(
            version=PROTOCOL_VERSION,
            vehicle_id=vehicle_id,
            token=token,
            agent_version=agent_version,
            profile=profile,
            profiles=list(profiles),
        )
        self.handler = handler
        self.backoff_min_s = backoff_min_s
        self.backoff_max_s = backoff_max_s
        self.hello_timeout_s = hello_timeout_s
        self.last_error = ""
        self._queue: deque[BaseModel | Heatmap] = deque(maxlen=queue_size)
        self._acks: deque[Ack] = deque()
        self._lock = threading.Lock()
        self._counts = dict.fromkeys(COUNTERS, 0)
        self._sender_idle = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._wake: asyncio.Event | None = None
        self._stop: asyncio.Event | None = None
        self._connected = threading.Event()
        self._thread = Background("gslink", self._run, join_timeout_s=5.0)
        self._handlers: set[asyncio.Task[None]] = set()
        self._executor = ThreadPoolExecutor(max_workers=1, thread_name_prefix="gslink-cmd")

    # ---- caller side (any thread) -----------------------------------------------------------
    def start(self) -> None:
        """Start the link thread (returns at once; connecting happens in the background)."""
        ready = threading.Event()
        if not self._thread.start(ready):
            raise RuntimeError("GroundStationLink already started")
        ready.wait()

    def stop(self, timeout_s: float = 5.0) -> None:
        """Close the connection and join the link thread."""
        loop, stop = self._loop, self._stop
        if loop is not None and stop is not None and not loop.is_closed():
            with contextlib.suppress(RuntimeError):
                loop.call_soon_threadsafe(stop.set)
        self._thread.stop(timeout_s)
        self._executor.shutdown(wait=False, cancel_futures=True)

    def send(self, item: BaseModel | Heatmap) -> bool:
        """Queue one telemetry message or heatmap; never blocks.

        Returns False when the queue was full and the oldest item was dropped to make room.
        """
        with self._lock:
            full = len(self._queue) == self._queue.maxlen
            if full:
                self._counts["dropped"] += 1
            self._queue.append(item)
            wake, self._sender_idle = self._sender_idle, False
        if wake:
            self._wake_sender()
        return not full

    @property
    def connected(self) -> bool:
        """True between an accepted hello and the loss of that connection."""
        return self._connected.is_set()

    def wait_connected(self, timeout_s: float) -> bool:
        return self._connected.wait(timeout_s)

    def stats(self) -> dict[str, int]:
        """Counters: sent, dropped, connects, rejected, commands, malformed, handler_errors,
        plus the current queue length ``queued``."""
        with self._lock:
            return {**self._counts, "queued": len(self._queue)}

    # ---- link thread ------------------------------------------------------------------------
    def _wake_sender(self) -> None:
        loop, wake = self._loop, self._wake
        if loop is not None and wake is not None:
            with contextlib.suppress(RuntimeError):  # loop already closed at shutdown
                loop.call_soon_threadsafe(wake.set)

    def _count(self, name: str) -> None:
        with self._lock:
            self._counts[name] += 1

    def _run(self, ready: threading.Event) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        self._wake, self._stop = asyncio.Event(), asyncio.Event()
        ready.set()
        try:
            loop.run_until_complete(self._main())
        finally:
            self._connected.clear()
            loop.close()

    async def _main(self) -> None:
        assert self._stop is not None
        attempt = 0
        while not self._stop.is_set():
            try:
                async with connect(
                    self.url,
                    open_timeout=self.hello_timeout_s,
                    ping_interval=5,
                    ping_timeout=10,
                    max_size=MAX_TEXT_BYTES + MAX_HEATMAP_SIDE**2,
                    close_timeout=1,
                ) as ws:
                    await self._handshake(ws)
                    attempt = 0
                    await self._session(ws)
            except _RejectedError as exc:
                self._count("rejected")
                self.last_error = f"rejected by station: {exc}"
                attempt = max(attempt, 8)  # a wrong token will not fix itself quickly
            except (OSError, TimeoutError, WebSocketException, ProtocolError) as exc:
                self.last_error = f"{type(exc).__name__}: {exc}"
            finally:
                self._connected.clear()
            if self._stop.is_set():
                break
            log.info("ground station link down (%s); retrying", self.last_error)
            delay = min(self.backoff_max_s, self.backoff_min_s * 2**attempt)
            attempt += 1
            with contextlib.suppress(TimeoutError):
                await asyncio.wait_for(self._stop.wait(), delay * random.uniform(0.5, 1.0))

    async def _handshake(self, ws: ClientConnection) -> None:
        await ws.send(encode(self.hello))
        reply = await asyncio.wait_for(ws.recv(), self.hello_timeout_s)
        msg = parse_station_message(reply)
        if isinstance(msg, Reject):
            raise _RejectedError(msg.reason)
        if not isinstance(msg, Welcome):
            raise ProtocolError(f"station message: expected 'welcome', got {msg.type!r}")
        with self._lock:
            self._counts["dropped"] += len(self._queue)
            self._queue.clear()
            self._acks.clear()
            self._counts["connects"] += 1
        self._connected.set()
        log.info("ground station link up: %s as %s", self.url, self.hello.vehicle_id)

    async def _session(self, ws: ClientConnection) -> None:
        assert self._stop is not None
        tasks = [
            asyncio.create_task(self._sender(ws)),
            asyncio.create_task(self._receiver(ws)),
            asyncio.create_task(self._stop.wait()),
        ]
        try:
            done, _ = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
            for task in done:
                task.result()  # re-raise the connection error that ended the session
        finally:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)

    def _next_item(self) -> Ack | BaseModel | Heatmap | None:
        with self._lock:
            if self._acks:
                return self._acks.popleft()
            if self._queue:
                return self._queue.popleft()
            self._sender_idle = True
            assert self._wake is not None
            self._wake.clear()
            return None

    async def _sender(self, ws: ClientConnection) -> None:
        assert self._wake is not None
        while True:
            item = self._next_item()
            if item is None:
                await self._wake.wait()
                continue
            await ws.send(item.encode() if isinstance(item, Heatmap) else encode(item))
            self._count("sent")

    async def _receiver(self, ws: ClientConnection) -> None:
        async for raw in ws:
            try:
                msg = parse_station_message(raw)
                if not isinstance(msg, Command):
                    raise ProtocolError(f"station message: unexpected {msg.type!r} after welcome")
            except ProtocolError as exc:
                self._count("malformed")
                log.warning("refused station message: %s", exc)
                cid = _command_id(raw)
                if cid is not None:
                    self._queue_ack(Ack.failure(cid, f"malformed command: {exc}"))
                continue
            self._count("commands")
            task = asyncio.create_task(self._handle(msg))
            self._handlers.add(task)
            task.add_done_callback(self._handlers.discard)

    async def _handle(self, cmd: Command) -> None:
        loop = asyncio.get_running_loop()
        ack = await loop.run_in_executor(self._executor, self._call_handler, cmd)
        self._queue_ack(ack)

    def _call_handler(self, cmd: Command) -> Ack:
        started = time.monotonic()
        try:
            ack = self.handler(cmd)
            if not isinstance(ack, Ack) or ack.id != cmd.id:
                raise TypeError(f"handler must return an Ack with id {cmd.id!r}, got {ack!r}")
        except Exception as exc:
            self._count("handler_errors")
            log.exception("command %s (%s) failed", cmd.id, cmd.body.kind)
            return Ack.failure(cmd, f"{cmd.body.kind} failed: {type(exc).__name__}: {exc}")
        log.info(
            "command %s (%s): ok=%s in %.1f ms",
            cmd.id,
            cmd.body.kind,
            ack.ok,
            (time.monotonic() - started) * 1e3,
        )
        return ack

    def _queue_ack(self, ack: Ack) -> None:
        with self._lock:
            self._acks.append(ack)
            self._sender_idle = False
        self._wake_sender()


def _command_id(raw: str | bytes) -> str | None:
    """The ``id`` of a malformed command, when it can still be read and is well-formed."""
    try:
        data = json.loads(raw)
    except (ValueError, UnicodeDecodeError):
        return None
    cid = data.get("id") if isinstance(data, dict) else None
    return cid if isinstance(cid, str) and re.fullmatch(COMMAND_ID_PATTERN, cid) else None

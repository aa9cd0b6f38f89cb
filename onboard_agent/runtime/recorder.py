"""On-board recording: raw capture folders of both radars, written off the flight path.

:meth:`Recorder.offer` is called by the pipelines with each frame's raw bytes; it only
appends to a bounded queue (frames beyond ``queue_frames`` are dropped and counted, never
waited for). A writer thread drains the queue into one capture folder per radar
(architecture.md 4.3) under ``<dir>/<UTC time>_<profile>/{down,front}/``, so a crash loses at
most the frames still queued and every folder replays. Disk errors stop the recording and
are reported through :attr:`Recorder.error`; the agent keeps flying.
"""

from __future__ import annotations

import datetime as dt
import queue
from pathlib import Path

from onboard_agent.background import Background
from onboard_agent.radar.capture import CaptureError, CaptureMeta, CaptureWriter
from onboard_agent.radar.profile import profile_name
from onboard_agent.radar.source import RadarSource

_STOP = ("", b"", False)


class Recorder:
    """Bounded-memory raw recorder for the agent's radars."""

    def __init__(self, root: Path, queue_frames: int = 64) -> None:
        self.root = Path(root)
        self.queue_frames = queue_frames
        self.error = ""
        self.session: Path | None = None
        self._queue: queue.Queue[tuple[str, bytes, bool]] = queue.Queue(queue_frames)
        self._writers: dict[str, CaptureWriter] = {}
        self._drainer = Background("recorder", self._drain, join_timeout_s=10.0)
        self._counts = {"rec_frames": 0, "rec_dropped": 0}

    @property
    def active(self) -> bool:
        return self._drainer.running

    def start(self, profile: str, sources: dict[str, RadarSource | None], notes: str = ""
              ) -> Path:
        """Open a new session folder with one capture per source; returns its path.
        ``notes`` (e.g. why the profile was switched) go into each capture.toml."""
        self.stop()
        stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%S")
        session = self.root / f"{stamp}_{profile}"
        writers = {}
        try:
            for role, src in sources.items():
                if src is None:
                    continue
                meta = CaptureMeta(board=src.radar.board, role=role,  # type: ignore[arg-type]
                                   profile=profile_name(src.profile) or profile,
                                   source=src.url,
                                   notes="recorded on board by the agent"
                                   + (f"; {notes}" if notes else ""))
                writers[role] = CaptureWriter(session / role, src.cfg_text, meta)
        except CaptureError as exc:
            for w in writers.values():
                w.close()
            self.error = str(exc)
            raise
        self.error = ""
        self.session = session
        self._writers = writers
        self._queue = queue.Queue(self.queue_frames)
        self._drainer.start()
        return session

    def offer(self, role: str, data: bytes, zero_filled: bool) -> None:
        """Queue one frame if recording; never blocks."""
        if not self._drainer.running or role not in self._writers:
            return
        try:
            self._queue.put_nowait((role, data, zero_filled))
        except queue.Full:
            self._counts["rec_dropped"] += 1

    def stop(self) -> None:
        """Finish the session: drain what is queued, close the folders."""
        if not self._drainer.running:
            return
        self._queue.put(_STOP)
        self._drainer.stop()

    def stats(self) -> dict[str, int]:
        return dict(self._counts)

    def _drain(self) -> None:
        writers = self._writers
        try:
            while True:
                role, data, zero_filled = self._queue.get()
                if not role:
                    break
                writers[role].write(data, zero_filled)
                self._counts["rec_frames"] += 1
        except (CaptureError, OSError) as exc:
            self.error = f"recording stopped: {exc}"
        finally:
            for w in writers.values():
                try:
                    w.close()
                except (CaptureError, OSError) as exc:
                    self.error = self.error or f"recording close failed: {exc}"
            self._drainer.stop()  # from its own thread: forgets it, so offer() stops queueing

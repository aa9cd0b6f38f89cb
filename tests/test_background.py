"""onboard_agent.background: the one thread helper (start/stop idempotent, restartable)."""

from __future__ import annotations

import threading

from onboard_agent.background import Background, Worker


def test_background_starts_once_stops_and_restarts() -> None:
    ticks: list[int] = []
    bg: Background

    def loop(step: int) -> None:
        while not bg.stopping.wait(0.005):
            ticks.append(step)

    bg = Background("ticker", loop, 1)
    assert not bg.running and bg.native_id is None and bg.stop()
    assert bg.start() and not bg.start()
    assert bg.running and bg.native_id is not None
    assert bg.stop() and not bg.running and not bg.alive
    n = len(ticks)
    assert bg.start(2) and bg.stop()  # a fresh thread, new arguments
    assert set(ticks[n:]) <= {2} and bg.stopping.is_set()


def test_a_loop_stopping_itself_forgets_its_thread() -> None:
    done = threading.Event()
    bg: Background

    def once() -> None:
        assert not bg.stop()  # from its own thread: asks, does not join itself
        done.set()

    bg = Background("once", once)
    bg.start()
    assert done.wait(2) and not bg.running


def test_worker_handles_in_order_and_drains() -> None:
    seen: list[int] = []
    w: Worker[int] = Worker("w", seen.append, maxlen=100)
    for i in range(50):
        w.offer(i)
    assert w.drain() and seen == list(range(50)) and w.dropped == 0
    w.close()


def test_a_failing_loop_is_reported_not_silent() -> None:
    reports: list[tuple[str, str]] = []
    done = threading.Event()

    def boom() -> None:
        done.set()
        raise RuntimeError("broken")

    bg = Background("boom", boom, nice=1, report=lambda level, text: reports.append((level, text)))
    bg.start()
    assert done.wait(2) and bg.stop()
    assert ("error", "boom thread failed: broken") in reports

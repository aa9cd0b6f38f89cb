"""LockstepClock: simulated time, one member thread at a time, in a fixed order."""

from __future__ import annotations

import threading

from onboard_agent.background import Background
from onboard_agent.flight.clock import LockstepClock


def test_members_run_in_time_order_and_time_jumps() -> None:
    clock = LockstepClock()
    log: list[tuple[str, float]] = []

    def ticker(name: str, period: float, n: int) -> None:
        for _ in range(n):
            clock.sleep(period)
            log.append((name, clock.now()))

    threads = [Background(name, ticker, name, period, 3, clock=clock)
               for name, period in (("a", 0.3), ("b", 0.2))]
    for t in threads:
        t.start()
    clock.sleep(10.0)  # the creator is a member: while it sleeps, the others run
    assert clock.now() == 10.0
    assert [n for n, _ in log] == ["b", "a", "b", "a", "b", "a"]
    # the tie at 0.6 s goes to the one that began waiting first (a, at 0.3 s; b at 0.4 s)
    assert [round(t, 9) for _, t in log] == [0.2, 0.3, 0.4, 0.6, 0.6, 0.9]
    for t in threads:
        t.stop()


def test_an_event_wakes_its_waiter_at_the_setters_time() -> None:
    clock = LockstepClock()
    ev = threading.Event()
    got: list[tuple[bool, float]] = []

    def waiter() -> None:
        got.append((clock.wait(ev, 5.0), clock.now()))

    def setter() -> None:
        clock.sleep(1.25)
        ev.set()

    for name, fn in (("w", waiter), ("s", setter)):
        Background(name, fn, clock=clock).start()
    clock.sleep(3.0)
    assert got == [(True, 1.25)]
    got.clear()
    ev.clear()
    Background("w2", waiter, clock=clock).start()
    clock.sleep(10.0)
    assert got == [(False, 8.0)]  # nobody set it: the 5 s timeout, from 3 s


def test_join_waits_in_simulated_time_and_release_frees_everyone() -> None:
    clock = LockstepClock()
    ticks: list[float] = []

    def body() -> None:
        while not clock.wait(loop.stopping, 0.5):
            ticks.append(clock.now())

    loop = Background("loop", body, clock=clock)
    loop.start()
    clock.sleep(2.0)
    assert loop.stop(timeout_s=1.0)  # joined through the clock: the loop saw its event
    # at 2.0 s the creator (waiting since 0 s) ran first and stopped the loop (since 1.5 s)
    assert ticks == [0.5, 1.0, 1.5]
    assert clock.now() == 2.0
    clock.release()
    t = clock.now()
    clock.sleep(0.01)  # real time now, continuing from the simulated time
    assert clock.now() >= t + 0.009


def test_a_thread_it_did_not_start_is_refused() -> None:
    clock = LockstepClock()
    errors: list[str] = []

    def outsider() -> None:
        try:
            clock.sleep(1.0)
        except RuntimeError as exc:
            errors.append(str(exc))

    t = threading.Thread(target=outsider, name="outsider")
    t.start()
    t.join(5)
    assert errors and "was not started by it" in errors[0]

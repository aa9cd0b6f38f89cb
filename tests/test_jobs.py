"""The job runner's end-of-stage summary: samples per second for sample-counted stages, seconds
per job for stages whose jobs are units of their own (flights, models)."""

from __future__ import annotations

from onboard_agent.jobs import PoolRunner, collect


def _square(x: int) -> list[int]:
    return [x * x] * x


def test_summary_counts_samples_or_jobs() -> None:
    lines: list[str] = []
    out = collect(PoolRunner(1, show=False), "s", _square, [(2,), (3,)], count=len,
                  progress=lines.append)
    assert out == [[4, 4], [9, 9, 9]]
    assert lines[0].startswith("s: 2 jobs done (0 already on disk), 0 failed, 0 retried; "
                               "5 samples in ")
    assert lines[1].endswith("samples/s") and ": 5 samples, " in lines[1]
    lines.clear()
    collect(PoolRunner(1, show=False), "f", _square, [(2,), (3,)], progress=lines.append)
    assert "samples" not in lines[0]
    assert ": 2 jobs, " in lines[1] and lines[1].endswith("s per job")

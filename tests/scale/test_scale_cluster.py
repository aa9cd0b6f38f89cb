"""The same datasets on a two-node Ray cluster in this machine (``ray.cluster_utils.Cluster``,
one CPU per node, everything on 127.0.0.1): byte-identical to one local process, with jobs
on both nodes; likewise the summaries of lockstep flights."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="ray (the `scale` extra) is not installed")

from scale_helpers import (  # noqa: E402
    dataset_hashes,
    fly_lockstep,
    make_both,
    workers_of,
)

from batmobility.scale import open_runner  # noqa: E402
from batmobility.scale.local_cluster import simulated_cluster  # noqa: E402
from batmobility.scale.ray_runner import RayRunner  # noqa: E402
from onboard_agent.jobs import PoolRunner  # noqa: E402


@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    """A head and a worker node of one CPU each; yields the head's address."""
    with simulated_cluster(2, 1) as address:
        yield address


def test_two_nodes_make_the_same_bytes_as_one_process(cluster: str, tmp_path: Path) -> None:
    assert cluster.startswith("127.0.0.1:")
    with open_runner(cluster, show=False) as runner:
        assert isinstance(runner, RayRunner) and runner.workers == 2
        assert len(ray.nodes()) == 2
        lines = make_both(tmp_path / "cluster", runner)
    nodes = {w.split(":")[0] for w in workers_of(lines, "flow 40hz")}
    assert len(nodes) == 2, lines  # both nodes ran flow jobs
    make_both(tmp_path / "pool", PoolRunner(1, show=False))
    assert dataset_hashes(tmp_path / "cluster") == dataset_hashes(tmp_path / "pool")


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_two_nodes_fly_the_summaries_of_one_process(cluster: str, flight_reference: str,
                                                    tmp_path: Path) -> None:
    """Three lockstep flights on the two nodes: results.json byte-identical to one local
    process's, flights on both nodes."""
    with open_runner(cluster, show=False) as runner:
        text, lines = fly_lockstep(tmp_path, runner)
    assert text == flight_reference
    assert len({w.split(":")[0] for w in workers_of(lines, "flight")}) == 2, lines

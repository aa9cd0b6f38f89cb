"""A simulated multi-node Ray cluster in this machine (``ray.cluster_utils.Cluster``): each
node its own raylet and object store, every address 127.0.0.1. For the placement tests and
``batmobility bench scale``; a real cluster is started as docs/scaling.md says."""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager

import ray
from ray.cluster_utils import Cluster

from batmobility.scale.ray_runner import loopback_only
from onboard_agent.jobs import environment


@contextmanager
def simulated_cluster(nodes: int = 2, cpus_per_node: int = 1) -> Iterator[str]:
    """Start ``nodes`` Ray nodes of ``cpus_per_node`` CPUs; yields the head's address (give
    it to :func:`batmobility.scale.open_runner`). Everything is stopped on exit."""
    temp = tempfile.mkdtemp(prefix="bm-rayc-")
    os.makedirs(os.path.join(temp, "ray"))
    cluster = None
    try:
        with environment({"RAY_TMPDIR": temp}), loopback_only():
            try:
                cluster = Cluster(initialize_head=True, head_node_args={
                    "num_cpus": cpus_per_node, "include_dashboard": False,
                    "temp_dir": os.path.join(temp, "ray")})
                for _ in range(nodes - 1):
                    cluster.add_node(num_cpus=cpus_per_node)
                yield str(cluster.address)
            finally:
                if ray.is_initialized():
                    ray.shutdown()
                if cluster is not None:
                    cluster.shutdown()
    finally:
        shutil.rmtree(temp, ignore_errors=True)

"""Running a stage's independent jobs on Ray: locally by default, on a cluster by address.

:func:`open_runner` is the one place the commands (``dataset make``, ``evaluate
visibility``, ``sweep``, ``train``, ``evaluate flight``) get their
:class:`~onboard_agent.jobs.JobRunner`: a local Ray instance of ``workers`` CPUs when Ray is
installed (the ``scale`` extra), the cluster at ``--ray-address`` / ``RAY_ADDRESS`` when one
is named, and the local process pool of :mod:`onboard_agent.jobs` when Ray is not installed
and no address is given. docs/scaling.md says how to start a cluster for it.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from contextlib import contextmanager

from onboard_agent.errors import UserError
from onboard_agent.jobs import DEFAULT_MAX_RETRIES, JobRunner, PoolRunner

RAY_ADDRESS_ENV = "RAY_ADDRESS"
LOCAL_WORKERS = 2
"""Workers of a local run when ``--workers`` is not given (this machine has two cores)."""
NO_RAY = ("{flag} needs Ray, which is not installed: `pip install '.[scale]'` "
          "(ray==2.60.0); without it jobs run in a local process pool")


def ray_available() -> bool:
    """Whether Ray can be imported (the ``scale`` extra is installed)."""
    try:
        import ray  # noqa: F401
    except ImportError:
        return False
    return True


@contextmanager
def open_runner(address: str | None = None, workers: int | None = None,
                max_retries: int = DEFAULT_MAX_RETRIES, show: bool = True
                ) -> Iterator[JobRunner]:
    """A runner for one command. ``address`` (else ``$RAY_ADDRESS``): a Ray cluster to use;
    ``workers``: jobs in flight at once (local default :data:`LOCAL_WORKERS`, the CPUs of the
    local Ray instance; on a cluster, default: as many as its resources allow)."""
    address = address or os.environ.get(RAY_ADDRESS_ENV) or None
    if not ray_available():
        if address:
            flag = "--ray-address" if os.environ.get(RAY_ADDRESS_ENV) != address \
                else f"{RAY_ADDRESS_ENV}={address}"
            raise UserError(NO_RAY.format(flag=flag))
        yield PoolRunner(workers or LOCAL_WORKERS, max_retries, show)
        return
    from batmobility.scale.ray_runner import RayRunner, ray_session

    n = workers or (None if address else LOCAL_WORKERS)
    with ray_session(address, n):
        yield RayRunner(n, max_retries, show)

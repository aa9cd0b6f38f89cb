"""Jobs on Ray on this machine (one local Ray session of 2 CPUs for the module) and in the
local process pool: placement-independent dataset bytes, retries after a real worker death,
resume after the driver is killed, the message without Ray."""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

ray = pytest.importorskip("ray", reason="ray (the `scale` extra) is not installed")

from scale_helpers import (  # noqa: E402
    ROOT,
    SEED,
    dataset_hashes,
    fly_lockstep,
    make_both,
    workers_of,
)

from batmobility.scale.ray_runner import RayRunner, ray_session  # noqa: E402
from onboard_agent.errors import UserError  # noqa: E402
from onboard_agent.jobs import JobFailed, PoolRunner, collect  # noqa: E402
from onboard_agent.sim.datasets.dataset import read_manifest  # noqa: E402


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> dict[str, str]:
    """The datasets made by one local pool process (no Ray)."""
    root = tmp_path_factory.mktemp("pool1")
    make_both(root, PoolRunner(1, show=False))
    return dataset_hashes(root)


@pytest.fixture(scope="module")
def session() -> Iterator[None]:
    """One local Ray instance of 2 CPUs for the module (start-up takes seconds)."""
    with ray_session(None, 2):
        yield


def test_local_ray_one_and_two_workers_make_the_same_bytes(
        session: None, reference: dict[str, str], tmp_path: Path) -> None:
    for workers in (1, 2):
        root = tmp_path / f"ray{workers}"
        lines = make_both(root, RayRunner(workers, show=False))
        assert dataset_hashes(root) == reference, workers
        assert len(workers_of(lines, "flow 40hz")) == workers, lines
    assert set(reference) >= {"flow_40hz/train.npz", "collision_40hz/test.npz",
                              "flow_40hz/meta.json"}


def test_a_two_worker_pool_makes_the_same_bytes(reference: dict[str, str],
                                                 tmp_path: Path) -> None:
    make_both(tmp_path, PoolRunner(2, show=False))
    assert dataset_hashes(tmp_path) == reference


def square_or_die_once(marker: str, x: int) -> int:
    """x squared; the first call of all (the one that creates ``marker``) kills its own
    process instead, as a crashed worker would."""
    try:
        fd = os.open(marker, os.O_CREAT | os.O_EXCL | os.O_WRONLY)
    except FileExistsError:
        return x * x
    os.close(fd)
    os._exit(3)


def always_fails(x: int) -> int:
    raise ValueError(f"job {x} is broken")


ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])


@pytest.mark.parametrize("kind", ["ray", "pool"])
def test_a_dead_worker_is_retried(kind: str, session: None, tmp_path: Path) -> None:
    runner = RayRunner(2, show=False) if kind == "ray" else PoolRunner(2, show=False)
    got: dict[int, int] = {}
    stats = runner.run("t", square_or_die_once, [(str(tmp_path / "m"), x) for x in range(5)],
                       got.__setitem__)
    assert [got[i] for i in range(5)] == [0, 1, 4, 9, 16]
    assert stats.done == 5 and stats.failed >= 1 and stats.retried == stats.failed
    if kind == "ray":  # one task died; the pool loses every job in flight with it
        assert stats.failed == 1


def test_a_job_failing_every_time_stops_the_stage(session: None) -> None:
    with pytest.raises(JobFailed, match=r"^t: job 0 \(1,\) failed 2 times, last: "
                       r"ValueError\('job 1 is broken'\)$"):
        collect(RayRunner(1, max_retries=1, show=False), "t", always_fails, [(1,)],
                progress=None)


def test_a_job_larger_than_any_node_is_refused_not_left_waiting(session: None) -> None:
    """On the 2-CPU local instance a 3-CPU job could never start (``evaluate flight
    --realtime --workers 1`` asked 2 CPUs of a 1-CPU instance and waited for ever)."""
    with pytest.raises(UserError, match=r"^t: each job asks for 3 CPUs and 0 GPUs, but the "
                       r"largest Ray node has 2 CPUs"):
        collect(RayRunner(1, show=False), "t", always_fails, [(1,)], progress=None, cpus=3.0)


LOOPBACK_HEX = {"0100007F", "0000000000000000FFFF00000100007F", "00000000000000000000000001000000"}
"""127.0.0.1, ::ffff:127.0.0.1 and ::1 as /proc/net/tcp{,6} write them (32-bit words in host
order)."""


def listening_addresses(port: int) -> set[str]:
    """Local addresses (hex, as in /proc/net/tcp and tcp6) of the sockets listening on
    ``port``."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            host, hex_port = local.split(":")
            if state == "0A" and int(hex_port, 16) == port:  # 0A: LISTEN
                found.add(host)
    return found


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="reads Linux's socket tables")
def test_the_local_instance_listens_on_loopback_only(session: None) -> None:
    """Ray 2.60 ignored ``_node_ip_address``: the GCS, the raylet and the object manager
    listened on every interface of the machine (``ss -ltn``: ``*:port``)."""
    node = ray.nodes()[0]
    assert node["NodeManagerAddress"] == "127.0.0.1"
    gcs_host, gcs_port = ray.get_runtime_context().gcs_address.rsplit(":", 1)
    assert gcs_host == "127.0.0.1"
    for port in (int(gcs_port), node["NodeManagerPort"], node["ObjectManagerPort"]):
        addresses = listening_addresses(port)
        assert addresses and addresses <= LOOPBACK_HEX, (port, addresses)


def _cli(args: list[str]) -> list[str]:
    return [sys.executable, "-c", "from batmobility.cli import main; main()", *args]


def test_killed_driver_resumes_to_the_same_bytes(reference: dict[str, str],
                                                 tmp_path: Path) -> None:
    args = ["dataset", "make", "--root", str(tmp_path), "--seed", str(SEED), "--kind", "flow",
            "--flow-train", "16", "--flow-val", "8", "--flow-test", "8", "--workers", "1"]
    temp = tempfile.mkdtemp(prefix="bmk-")  # the killed Ray's folder (short: socket paths)
    env = {**os.environ, "PYTHONPATH": str(ROOT), "TMPDIR": temp}
    proc = subprocess.Popen(_cli(args), cwd=ROOT, env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    parts = tmp_path / "flow_40hz" / ".parts"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None and not read_manifest(parts):
        time.sleep(0.05)
    assert proc.poll() is None, "finished before it could be killed"
    os.killpg(proc.pid, signal.SIGKILL)  # the driver and the Ray instance it started
    proc.wait()
    finished = len(read_manifest(parts))
    assert 1 <= finished < 6
    again = subprocess.run(_cli(args), cwd=ROOT, env=env, capture_output=True, text=True,
                           check=False)
    shutil.rmtree(temp, ignore_errors=True)
    assert again.returncode == 0, again.stderr
    assert f"({finished} already on disk)" in again.stdout
    flow = {k: v for k, v in reference.items() if k.startswith("flow_40hz/")}
    assert dataset_hashes(tmp_path) == flow


def test_a_ray_address_without_ray_is_a_clear_error(tmp_path: Path) -> None:
    no_ray = "import sys; sys.modules['ray'] = None; from batmobility.cli import main; main()"
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("RAY_ADDRESS", None)
    out = subprocess.run([sys.executable, "-c", no_ray, "dataset", "make", "--root",
                          str(tmp_path), "--ray-address", "127.0.0.1:6379"], cwd=ROOT, env=env,
                         capture_output=True, text=True, check=False)
    assert out.returncode == 2
    assert "--ray-address needs Ray, which is not installed: `pip install '.[scale]'`" \
        in out.stderr
    env["RAY_ADDRESS"] = "127.0.0.1:6379"
    out = subprocess.run([sys.executable, "-c", no_ray, "dataset", "make", "--root",
                          str(tmp_path)], cwd=ROOT, env=env, capture_output=True, text=True,
                         check=False)
    assert out.returncode == 2 and "RAY_ADDRESS=127.0.0.1:6379 needs Ray" in out.stderr
    local = ("import sys; sys.modules['ray'] = None\n"
             "from batmobility.scale import open_runner\n"
             "with open_runner(workers=3) as r: print(type(r).__name__, r.workers)")
    env.pop("RAY_ADDRESS")
    out = subprocess.run([sys.executable, "-c", local], cwd=ROOT, env=env,
                         capture_output=True, text=True, check=True)
    assert out.stdout.split() == ["PoolRunner", "3"]


@pytest.mark.slow
@pytest.mark.timeout(1800)
def test_flights_on_two_ray_workers_give_the_summaries_of_one_process(
        session: None, flight_reference: str, tmp_path: Path) -> None:
    """Three lockstep flights as Ray tasks on 2 workers (one CPU each: both fly at once):
    results.json is byte-identical to one local process's (``flight_reference``), the
    report in job order."""
    import json

    text, lines = fly_lockstep(tmp_path, RayRunner(2, show=False))
    assert text == flight_reference
    data = json.loads(text)
    assert data["clock"] == "lockstep"
    assert [m["seed"] for m in data["missions"]] == [0]
    assert data["missions"][0]["state"] == "finished"
    assert [r["profile"] for r in data["loiter"]] == ["40hz"] and data["segments"]
    assert any(line.startswith("flight: 3 jobs done") for line in lines), lines
    assert len(workers_of(lines, "flight")) == 2, lines


@pytest.mark.slow
@pytest.mark.timeout(900)
def test_the_real_time_switch_runs_as_a_ray_task(session: None, tmp_path: Path) -> None:
    """The profile switch flies in real time (its switch time is the radar's wall-clock
    restart), as a Ray task asking for the real-time two CPUs; its numbers are not compared
    between placements."""
    import json

    from batmobility.evaluate_flight import evaluate_flight

    lines: list[str] = []
    ev = evaluate_flight(tmp_path, [], 0, progress=lines.append, runner=RayRunner(2, show=False))
    assert ev.switch is not None and ev.switch.first_heatmap_ms > 0
    assert json.loads((tmp_path / "results.json").read_text())["switch"] is not None
    assert any(line.startswith("flight real-time: 1 jobs done") for line in lines), lines

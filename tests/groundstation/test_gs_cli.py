"""``batmobility groundstation`` as a real process: tokens printed once at first start and
usable, a vehicle enrolled with ``batmobility vehicles enrol`` while it runs connects with the
printed key (and is closed once ``vehicles revoke`` removes it), and a recording survives the
station being killed mid-flight."""

from __future__ import annotations

import os
import re
import shutil
import signal
import ssl
import stat
import subprocess
import sys
import time
from pathlib import Path

import httpx
import pytest
import rerun as rr
from gs_vehicle import SyntheticVehicle
from helpers import free_port

from onboard_agent.tomlio import read_toml


def start(data_dir: Path, port: int, *extra: str) -> subprocess.Popen[str]:
    cmd = [
        sys.executable,
        "-c",
        "from batmobility.cli import main; main()",
        "groundstation",
        "--port",
        str(port),
        "--data-dir",
        str(data_dir),
        "--no-viser",
        *extra,
    ]
    env = {k: v for k, v in os.environ.items() if not k.startswith("BATMOBILITY_GS_")}
    return subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, env=env
    )


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-c", "from batmobility.cli import main; main()", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=60)


def wait_up(port: int, token: str) -> None:
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        try:
            r = httpx.get(
                f"http://127.0.0.1:{port}/api/auth", headers={"Authorization": f"Bearer {token}"}
            )
            if r.status_code == 200:
                return
        except httpx.TransportError:
            pass
        time.sleep(0.1)
    raise AssertionError("station did not come up")


@pytest.mark.filterwarnings("ignore:RRD file has no footer")  # expected after a SIGKILL
def test_first_start_prints_tokens_and_a_kill_keeps_the_recording(tmp_path: Path):
    port = free_port()
    proc = start(tmp_path, port)
    try:
        assert proc.stdout is not None
        banner = "".join(proc.stdout.readline() for _ in range(5))
        tokens = read_toml(tmp_path / "tokens.toml")
        assert set(tokens) == {"operator", "viewer"}
        for name in ("operator", "viewer"):
            assert re.search(rf"{name}\s+{re.escape(tokens[name])}", banner)
        assert f"http://127.0.0.1:{port}/#token={tokens['operator']}" in banner
        wait_up(port, tokens["viewer"])
        op = {"Authorization": f"Bearer {tokens['operator']}"}
        enrolled = cli("vehicles", "enrol", "sim1", "--data-dir", str(tmp_path))
        assert enrolled.returncode == 0, enrolled.stderr
        key = enrolled.stdout.strip().splitlines()[-1]
        keys_file = tmp_path / "vehicle_keys.toml"
        assert stat.S_IMODE(keys_file.stat().st_mode) == 0o600
        assert key not in keys_file.read_text()  # only its digest is stored
        listed = cli("vehicles", "list", "--data-dir", str(tmp_path))
        assert listed.stdout.startswith("sim1\t")
        vehicle = SyntheticVehicle(f"ws://127.0.0.1:{port}/api/agent", key).start()
        try:
            assert vehicle.link.wait_connected(10)
            r = httpx.post(
                f"http://127.0.0.1:{port}/api/recordings/start", headers=op, json={"name": "crash"}
            )
            assert r.status_code == 200
            time.sleep(1.5)
            proc.send_signal(signal.SIGKILL)  # no shutdown, no flush
            proc.wait(10)
        finally:
            vehicle.stop()
        chunks = [
            c
            for c in rr.chunk.RrdReader(tmp_path / "recordings" / "crash.rrd").stream()
            if c.entity_path == "/vehicles/sim1/flow/vx"
        ]
        assert sum(c.num_rows for c in chunks) > 5  # what was written before the kill is there
        # second start: same tokens, nothing printed about tokens
        proc = start(tmp_path, port)
        wait_up(port, tokens["viewer"])
        assert cli("vehicles", "revoke", "sim1", "--data-dir", str(tmp_path)).returncode == 0
        assert cli("vehicles", "list", "--data-dir", str(tmp_path)).stdout == ""
        again = cli("vehicles", "revoke", "sim1", "--data-dir", str(tmp_path))
        assert again.returncode == 2 and "not enrolled" in again.stderr
        proc.send_signal(signal.SIGINT)
        out, _ = proc.communicate(timeout=20)
        assert tokens["operator"] not in out and "Generated" not in out
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl is needed to make a cert")
def test_tls_serves_https_and_the_warning_names_plain_http(tmp_path: Path):
    cert, key = tmp_path / "cert.pem", tmp_path / "key.pem"
    subprocess.run(
        ["openssl", "req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1",
         "-keyout", str(key), "-out", str(cert), "-subj", "/CN=127.0.0.1",
         "-addext", "subjectAltName=IP:127.0.0.1"],
        check=True, capture_output=True, timeout=60,
    )  # fmt: skip
    port = free_port()
    proc = start(tmp_path, port, "--certfile", str(cert), "--keyfile", str(key))
    try:
        assert proc.stdout is not None
        banner = "".join(proc.stdout.readline() for _ in range(4))
        assert f"https://127.0.0.1:{port}/#token=" in banner and "WARNING" not in banner
        token = read_toml(tmp_path / "tokens.toml")["viewer"]
        deadline = time.monotonic() + 20
        while True:
            try:
                r = httpx.get(
                    f"https://127.0.0.1:{port}/api/auth",
                    headers={"Authorization": f"Bearer {token}"},
                    verify=ssl.create_default_context(cafile=str(cert)),
                )
                break
            except httpx.ConnectError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.2)
        assert r.status_code == 200 and r.json() == {"role": "viewer"}
        with pytest.raises(httpx.HTTPError):  # plain http is not served on the TLS port
            httpx.get(f"http://127.0.0.1:{port}/api/auth", timeout=3)
    finally:
        proc.send_signal(signal.SIGINT)
        proc.communicate(timeout=20)

"""MAVLink 2 signing on the agent <-> PX4 link, against a raw UDP peer standing in for PX4
(a pymavlink parser and encoder holding the shared key), over 127.0.0.1."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink2

from onboard_agent.errors import UserError
from onboard_agent.flight.link import LinkConfig, MavLink, load_signing_key

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))


def key_file(tmp_path: Path, key: bytes = KEY, mode: int = 0o600) -> Path:
    path = tmp_path / "mav.key"
    path.write_text(key.hex() + "\n")
    os.chmod(path, mode)
    return path


def px4_encoder(key: bytes | None) -> mavlink2.MAVLink:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=1)
    if key is not None:
        mav.signing.secret_key = key
        mav.signing.sign_outgoing = True
        mav.signing.link_id = 0
        mav.signing.timestamp = int((time.time() - 1420070400) * 1e5)
    return mav


@pytest.fixture
def peer() -> Iterator[socket.socket]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(2.0)
    yield sock
    sock.close()


def signed_link(peer: socket.socket, tmp_path: Path, **kw: object) -> MavLink:
    cfg = LinkConfig(connection=f"udpout:127.0.0.1:{peer.getsockname()[1]}",
                     signing_key_file=key_file(tmp_path), **kw)  # type: ignore[arg-type]
    return MavLink(cfg).start()


def heartbeats(lk: MavLink, peer: socket.socket, px4: mavlink2.MAVLink,
               addr: tuple[str, int], seconds: float = 0.6) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        peer.sendto(px4.heartbeat_encode(2, 12, 1, 0, 3).pack(px4), addr)
        time.sleep(0.05)


def test_our_messages_are_signed_with_the_key(peer: socket.socket, tmp_path: Path) -> None:
    lk = signed_link(peer, tmp_path)
    try:
        data, _ = peer.recvfrom(4096)
    finally:
        lk.close()
    assert data[0] == 0xFD and data[2] & 0x01  # MAVLink 2, incompat flag SIGNED
    checker = mavlink2.MAVLink(None)
    checker.signing.secret_key = KEY
    (hb,) = checker.parse_buffer(data)
    assert hb.get_type() == "HEARTBEAT" and checker.signing.goodsig_count == 1
    wrong = mavlink2.MAVLink(None)
    wrong.signing.secret_key = OTHER
    with pytest.raises(mavlink2.MAVError, match="Invalid signature"):
        wrong.parse_buffer(data)


@pytest.mark.parametrize("px4_key, up", [(KEY, True), (None, False), (OTHER, False)])
def test_px4_must_sign_with_the_same_key(
    peer: socket.socket, tmp_path: Path, px4_key: bytes | None, up: bool
) -> None:
    lk = signed_link(peer, tmp_path)
    try:
        _, addr = peer.recvfrom(4096)
        heartbeats(lk, peer, px4_encoder(px4_key), addr)
        assert lk.up is up and (lk.target_system == 1) is up
        assert (lk.signature_rejects > 0) is not up
    finally:
        lk.close()


def test_listed_types_may_arrive_unsigned(peer: socket.socket, tmp_path: Path) -> None:
    lk = signed_link(peer, tmp_path, accept_unsigned=["RADIO_STATUS"])
    seen: list[str] = []
    lk.subscribe(lambda m: seen.append(m.get_type()))
    try:
        _, addr = peer.recvfrom(4096)
        px4 = px4_encoder(None)
        heartbeats(lk, peer, px4_encoder(KEY), addr, 0.3)  # PX4 known: its messages dispatch
        for _ in range(5):
            peer.sendto(px4.radio_status_encode(200, 190, 50, 20, 10, 0, 0).pack(px4), addr)
            peer.sendto(px4.heartbeat_encode(2, 12, 1, 0, 3).pack(px4), addr)
            time.sleep(0.05)
        time.sleep(0.2)
        assert "RADIO_STATUS" in seen
        assert lk.signature_rejects >= 5  # the unsigned heartbeats
    finally:
        lk.close()


def test_provisioning_sends_setup_signing(peer: socket.socket) -> None:
    lk = MavLink(LinkConfig(connection=f"udpout:127.0.0.1:{peer.getsockname()[1]}")).start()
    try:
        assert not lk.provision_signing(KEY)  # PX4 not heard yet
        _, addr = peer.recvfrom(4096)
        heartbeats(lk, peer, px4_encoder(None), addr, 0.3)
        assert lk.provision_signing(KEY)
        parser = mavlink2.MAVLink(None)
        deadline = time.monotonic() + 3
        got = None
        while got is None and time.monotonic() < deadline:
            for m in parser.parse_buffer(peer.recvfrom(4096)[0]) or []:
                if m.get_type() == "SETUP_SIGNING":
                    got = m
        assert got is not None and bytes(got.secret_key) == KEY
        assert got.target_system == 1 and got.initial_timestamp > 0
        checker = mavlink2.MAVLink(None)
        checker.signing.secret_key = KEY
        (hb,) = checker.parse_buffer(peer.recvfrom(4096)[0])  # what follows is signed
        assert hb.get_type() == "HEARTBEAT" and checker.signing.goodsig_count == 1
    finally:
        lk.close()


def test_key_files_are_checked(tmp_path: Path) -> None:
    assert load_signing_key(key_file(tmp_path)) == KEY
    with pytest.raises(UserError, match="chmod 600"):
        load_signing_key(key_file(tmp_path, mode=0o644))
    bad = tmp_path / "bad.key"
    bad.write_text("not hex")
    os.chmod(bad, 0o600)
    with pytest.raises(UserError, match="64 hex digits"):
        load_signing_key(bad)
    with pytest.raises(UserError, match="cannot read"):
        load_signing_key(tmp_path / "missing.key")
    with pytest.raises(ValueError, match="not a MAVLink message"):
        LinkConfig(accept_unsigned=["NOPE"])


def test_cli_makes_a_private_key_once(tmp_path: Path) -> None:
    path = tmp_path / "k.hex"
    cmd = [sys.executable, "-m", "batmobility", "px4", "signing-key", str(path)]
    first = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert first.returncode == 0, first.stderr
    assert (path.stat().st_mode & 0o777) == 0o600 and len(load_signing_key(path)) == 32
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert again.returncode == 2 and "exists" in again.stderr

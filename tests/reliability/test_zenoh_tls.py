"""Security (issue 7): Zenoh TLS and access control through ``--zenoh-config``, and every server
bound to loopback unless told otherwise.

* A CA, a server certificate (CN and SAN localhost / 127.0.0.1) and a second, unrelated CA are made
  with ``openssl`` for the test. ``arms-emulator --zenoh-config server.json5`` listens on
  ``tls/127.0.0.1:PORT`` only. A client whose config trusts the CA receives joint states; a client
  trusting the other CA, and a plain-TCP client on the same port, receive nothing.
* An ``access_control`` config (Zenoh 1.x rules, subjects, policies) that denies ingress ``put`` on
  the left arm's command key: the right arm follows its commands, the left one never does, and
  both arms' states still flow.
* ``vehicle-sim`` and ``arms-emulator`` started without a listen address: every listening TCP
  socket and every UDP socket of the process is on 127.0.0.1 (from /proc/net and the process's
  file descriptors).
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from aerial_interfaces.bus import Keys, open_session
from companion.arm_client import ArmClient
from tests.reliability import unique_namespace
from tests.support.ports import free_port
from tests.support.processes import Proc


def _openssl(*args: str, cwd: Path) -> None:
    r = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, f"openssl {' '.join(args)}: {r.stderr}"


@pytest.fixture(scope="module")
def pki(tmp_path_factory) -> Path:
    """ca.pem/ca.key, server.pem/server.key signed by it, and an unrelated wrong-ca.pem."""
    d = tmp_path_factory.mktemp("pki")
    ec = ("-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes")
    for name in ("ca", "wrong-ca"):
        _openssl("req", "-x509", *ec, "-keyout", f"{name}.key", "-out", f"{name}.pem", "-days", "2",
                 "-subj", f"/CN=aerial-tpik {name}", "-addext", "basicConstraints=critical,CA:TRUE",
                 "-addext", "keyUsage=critical,keyCertSign,cRLSign", cwd=d)
    _openssl("req", *ec, "-keyout", "server.key", "-out", "server.csr", "-subj", "/CN=localhost", cwd=d)
    (d / "server.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\nbasicConstraints=CA:FALSE\n"
                                  "keyUsage=digitalSignature\nextendedKeyUsage=serverAuth\n")
    _openssl("x509", "-req", "-in", "server.csr", "-CA", "ca.pem", "-CAkey", "ca.key", "-CAcreateserial",
             "-out", "server.pem", "-days", "2", "-extfile", "server.ext", cwd=d)
    return d


@pytest.fixture
def procs() -> Iterator[list[Proc]]:
    started: list[Proc] = []
    yield started
    for p in started:
        p.stop(signal.SIGKILL)


class _Counter:
    def __init__(self, session, key: str) -> None:
        self.n = 0
        self.lock = threading.Lock()
        self.sub = session.declare_subscriber(key, self._on)

    def _on(self, _sample) -> None:
        with self.lock:
            self.n += 1


def _wait(predicate, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        assert time.monotonic() < deadline, f"timed out after {timeout_s} s waiting for {what}"
        time.sleep(0.02)


def test_tls_only_a_client_trusting_the_ca_gets_joint_states(pki: Path, procs: list[Proc], tmp_path: Path) -> None:
    ns, port = unique_namespace(), free_port()
    server = tmp_path / "server.json5"
    server.write_text(json.dumps({
        "listen": {"endpoints": [f"tls/127.0.0.1:{port}"]},
        "transport": {"link": {"tls": {
            "listen_private_key": str(pki / "server.key"),
            "listen_certificate": str(pki / "server.pem"),
        }}},
    }, indent=2))
    clients = {}
    for name, ca in (("good", "ca.pem"), ("wrong", "wrong-ca.pem")):
        cfg = tmp_path / f"client-{name}.json5"
        cfg.write_text(json.dumps({"transport": {"link": {"tls": {"root_ca_certificate": str(pki / ca)}}}}))
        clients[name] = cfg
    emu = Proc("arms-emulator", "--zenoh-config", str(server), "--namespace", ns)
    procs.append(emu)
    key = Keys(ns).arm_state("left")
    sessions = {
        "good": open_session(connect=[f"tls/localhost:{port}"], config_file=clients["good"]),
        "good by address": open_session(connect=[f"tls/127.0.0.1:{port}"], config_file=clients["good"]),
        "wrong CA": open_session(connect=[f"tls/localhost:{port}"], config_file=clients["wrong"]),
        "plain TCP": open_session(connect=[f"tcp/127.0.0.1:{port}"]),
    }
    counters = {name: _Counter(s, key) for name, s in sessions.items()}
    try:
        _wait(lambda: counters["good"].n >= 50 and counters["good by address"].n >= 50, 20,
              "joint states over TLS")
        time.sleep(1.0)  # 100 more states were published meanwhile
        assert counters["wrong CA"].n == 0
        assert counters["plain TCP"].n == 0
        assert emu.proc.poll() is None
        print("\n[zenoh tls] states received: " + ", ".join(f"{k} {c.n}" for k, c in counters.items()))
    finally:
        for s in sessions.values():
            s.close()


def test_access_control_denies_commands_on_a_key(procs: list[Proc], tmp_path: Path) -> None:
    ns, port = unique_namespace(), free_port()
    keys = Keys(ns)
    acl = tmp_path / "acl.json5"
    acl.write_text(json.dumps({
        "listen": {"endpoints": [f"tcp/127.0.0.1:{port}"]},
        "access_control": {
            "enabled": True,
            "default_permission": "allow",
            "rules": [{"id": "no-left-arm-commands", "permission": "deny", "flows": ["ingress"],
                       "messages": ["put"], "key_exprs": [keys.arm_command("left")]}],
            "subjects": [{"id": "everyone"}],
            "policies": [{"rules": ["no-left-arm-commands"], "subjects": ["everyone"]}],
        },
    }, indent=2))
    procs.append(Proc("arms-emulator", "--zenoh-config", str(acl), "--namespace", ns))
    session = open_session(connect=[f"tcp/127.0.0.1:{port}"])
    client = ArmClient(session, ns)
    try:
        _wait(lambda: client.latest_state("left") is not None and client.latest_state("right") is not None,
              20, "the first states")
        home = {side: np.array(client.latest_state(side).reference_rad) for side in ("left", "right")}
        target = home["left"] + np.array([0.3, -0.3, 0.2, 0.3])
        t_end = time.monotonic() + 1.5
        while time.monotonic() < t_end:
            client.send("left", target)
            client.send("right", target)
            time.sleep(0.01)
        right, left = client.latest_state("right"), client.latest_state("left")
        np.testing.assert_allclose(right.reference_rad, target, atol=1e-6)  # allowed: tracked
        np.testing.assert_allclose(left.reference_rad, home["left"], atol=1e-9)  # denied: never arrived
        np.testing.assert_allclose(left.position_rad, home["left"], atol=0.01)
        assert not client.health("left").stale and not client.health("right").stale  # states still flow
    finally:
        client.close()
        session.close()


# ------------------------------------------------------------------ loopback by default


def _socket_inodes(pid: int) -> set[int]:
    out = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            link = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if link.startswith("socket:["):
            out.add(int(link[8:-1]))
    return out


def _decode_address(hex_addr: str) -> str:
    ip_hex, port_hex = hex_addr.split(":")
    raw = bytes.fromhex(ip_hex)
    if len(raw) == 4:
        ip = socket.inet_ntop(socket.AF_INET, raw[::-1])
    else:  # IPv6: four little-endian 32-bit words
        ip = socket.inet_ntop(socket.AF_INET6, b"".join(raw[i:i + 4][::-1] for i in range(0, 16, 4)))
    return f"{ip}:{int(port_hex, 16)}"


def _bound_sockets(pid: int) -> list[tuple[str, str]]:
    """(protocol, local address) of the process's listening TCP and its UDP sockets."""
    inodes = _socket_inodes(pid)
    out = []
    for proto in ("tcp", "tcp6", "udp", "udp6"):
        with open(f"/proc/net/{proto}") as f:
            for line in f.readlines()[1:]:
                cols = line.split()
                local, state, inode = cols[1], cols[3], int(cols[9])
                if inode in inodes and (proto.startswith("udp") or state == "0A"):  # 0A: LISTEN
                    out.append((proto, _decode_address(local)))
    return out


def test_servers_bind_to_loopback_unless_told_otherwise(procs: list[Proc]) -> None:
    ns = unique_namespace()
    bus = f"tcp/127.0.0.1:{free_port()}"
    # No listen address given (only where to connect, and free ports instead of PX4's fixed ones,
    # so this runs beside other tests): both fall back to their own defaults.
    emu = Proc("arms-emulator", "--zenoh-connect", bus, "--namespace", ns)
    procs.append(emu)
    sim = Proc("vehicle-sim", "--namespace", ns, "--zenoh-connect", bus,
               "--api-local-port", str(free_port(socket.SOCK_DGRAM)),
               "--gcs-local-port", str(free_port(socket.SOCK_DGRAM)))
    procs.append(sim)
    time.sleep(0.5)
    for p, name, want in ((emu, "arms-emulator", {"tcp"}), (sim, "vehicle-sim", {"tcp", "udp"})):
        bound = _bound_sockets(p.proc.pid)
        assert want <= {proto.rstrip("6") for proto, _ in bound}, f"{name}: {bound}"
        for proto, addr in bound:
            host = addr.rsplit(":", 1)[0]
            assert host in ("127.0.0.1", "::1"), f"{name} has a {proto} socket on {addr}: {bound}"
        print(f"\n[loopback] {name}: " + ", ".join(f"{proto} {addr}" for proto, addr in bound))

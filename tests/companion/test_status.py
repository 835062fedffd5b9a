"""`companion status` against a PX4-like peer on real UDP and the real arm emulator over Zenoh."""

from __future__ import annotations

import re
import subprocess
import sys
import time
import uuid

import pytest
from typer.testing import CliRunner

from companion.cli import app
from tests.support.mini_px4 import MiniPx4
from tests.support.ports import free_tcp_port, free_udp_port


@pytest.fixture
def peer_port():
    port = free_udp_port()
    peer = MiniPx4(port, heartbeat_hz=2.0)
    peer.custom_mode = 0x60000  # OFFBOARD
    peer.armed = True
    peer.position_ned = [1.25, -0.5, -2.0]
    peer.start()
    try:
        yield port, peer
    finally:
        peer.close()


def test_one_shot_status_with_arms(peer_port):
    port, peer = peer_port
    ns = f"st_{uuid.uuid4().hex[:8]}"
    endpoint = f"tcp/127.0.0.1:{free_tcp_port()}"
    arms = subprocess.Popen([sys.executable, "-m", "arms.cli", "--zenoh-listen", endpoint, "--namespace", ns],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        time.sleep(1.0)
        assert arms.poll() is None, arms.stderr.read().decode()
        peer.statustext("Takeoff detected")
        result = CliRunner().invoke(app, ["status", "--mavlink", f"udpin://127.0.0.1:{port}",
                                          "--zenoh-connect", endpoint, "--namespace", ns, "--timeout", "10"])
    finally:
        arms.terminate()
        arms.wait(timeout=10)
    out = result.output
    assert result.exit_code == 0, out
    assert "OFFBOARD (custom_mode 0x60000, base_mode 153)" in out
    assert "ARMED" in out and "ACTIVE" in out
    assert re.search(r"position NED \[m\]\s+\(\+1\.25, -0\.50, -2\.00\)", out), out
    assert "connected" in out and "system 1, component 1" in out
    assert re.search(r"ATTITUDE\s+\d+\.\d", out)
    # both arms answered with their joint states (arms at rest)
    assert re.search(r"left\s+ok\s+0\.\d+", out), out
    assert re.search(r"right\s+ok\s+0\.\d+", out), out


def test_watch_mode_and_errors(peer_port):
    port, _ = peer_port
    runner = CliRunner()
    result = runner.invoke(app, ["status", "--mavlink", f"udpin://127.0.0.1:{port}", "--watch",
                                 "--duration", "1.0", "--period", "0.25"])
    assert result.exit_code == 0, result.output
    assert "OFFBOARD" in result.output
    silent = runner.invoke(app, ["status", "--mavlink", f"udpin://127.0.0.1:{free_udp_port()}", "--timeout", "0.3"])
    assert silent.exit_code == 1
    assert "no vehicle heartbeat on udpin://127.0.0.1:" in silent.output and "within 0.3 s" in silent.output
    bad = runner.invoke(app, ["status", "--mavlink", "udpin://127.0.0.1"])
    assert bad.exit_code == 2
    assert "--mavlink: MAVLink URL 'udpin://127.0.0.1' is not valid: the port is missing" in bad.output
    neg = runner.invoke(app, ["status", "--mavlink", "udpin://127.0.0.1:9", "--timeout", "-1"])
    assert neg.exit_code == 2 and "--timeout must be a positive number of seconds, got -1.0" in neg.output

"""``arms-emulator`` command line: defaults, clear errors with exit code 2, clean SIGTERM."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time

import pytest
from typer.testing import CliRunner

from aerial_interfaces.bus import Keys, build_config, open_session
from arms.cli import app
from arms.emulator import default_listen

from .conftest import Emulator


def test_no_arguments_listens_on_loopback_7447_with_scouting_off():
    listen = default_listen([], [], None)
    assert listen == ["tcp/127.0.0.1:7447"]
    config = build_config(listen=listen)
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(config.get_json("scouting/multicast/enabled")) is False
    # an explicit endpoint replaces the default; connecting alone does not listen on 7447
    assert default_listen(["tcp/127.0.0.1:9000"], [], None) == ["tcp/127.0.0.1:9000"]
    assert default_listen([], ["tcp/127.0.0.1:7447"], None) == []


def test_help_lists_every_option():
    result = CliRunner().invoke(app, ["--help"], prog_name="arms-emulator")
    assert result.exit_code == 0
    for option in ("--zenoh-listen", "--zenoh-connect", "--zenoh-config", "--namespace", "--rate-hz",
                   "--stuck-joint", "--stuck-after-s", "--drop-fraction", "--added-latency-s", "--seed", "--lockstep"):
        assert option in result.output


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--drop-fraction", "1.5"], "--drop-fraction"),
        (["--stuck-joint", "middle:2"], "--stuck-joint"),
        (["--stuck-joint", "left:4"], "INDEX in 0..3"),
        (["--rate-hz", "0"], "--rate-hz"),
        (["--rate-hz", "fast"], "--rate-hz"),
        (["--added-latency-s", "-0.1"], "--added-latency-s"),
        (["--latency-s", "nan"], "--latency-s"),
        (["--namespace", "bad ns!"], "--namespace"),
        (["--zenoh-listen", "127.0.0.1:7447"], "--zenoh-listen"),
        (["--zenoh-config", "/nonexistent/zenoh.json5"], "--zenoh-config"),
        (["--no-such-option"], "--no-such-option"),
    ],
)
def test_bad_arguments_exit_2_with_a_clear_message(args, needle):
    result = CliRunner().invoke(app, args, prog_name="arms-emulator")
    assert result.exit_code == 2, result.output
    assert needle in result.output
    assert result.exception is None or isinstance(result.exception, SystemExit)


def test_bad_zenoh_config_file_in_a_real_process(tmp_path):
    bad = tmp_path / "zenoh.json5"
    bad.write_text("{ this is not json5 ")
    proc = subprocess.run(
        [sys.executable, "-m", "arms.cli", "--zenoh-config", str(bad)], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    assert "--zenoh-config" in proc.stderr and "Traceback" not in proc.stderr


def test_port_taken_is_a_clear_error_and_sigterm_exits_cleanly():
    emu = Emulator()
    try:
        proc = subprocess.run(
            [sys.executable, "-m", "arms.cli", "--zenoh-listen", emu.endpoint], capture_output=True, text=True, timeout=60
        )
        assert proc.returncode == 1
        assert "cannot open the Zenoh session" in proc.stderr and "Traceback" not in proc.stderr
    finally:
        assert emu.stop(signal.SIGTERM) == 0
    assert "Traceback" not in emu.proc.stderr.read()


def test_connect_only_listens_on_loopback_only():
    config = build_config(connect=["tcp/127.0.0.1:7447"])
    assert json.loads(config.get_json("listen/endpoints")) == ["tcp/127.0.0.1:0"]
    assert json.loads(config.get_json("connect/endpoints")) == ["tcp/127.0.0.1:7447"]


def test_zenoh_config_file_alone(tmp_path):
    port_file = tmp_path / "zenoh.json5"
    emu = None
    try:
        from tests.support.ports import free_port

        port = free_port()
        port_file.write_text(
            '{ // a Zenoh JSON5 file: listen where the file says\n'
            f'  mode: "peer", listen: {{ endpoints: ["tcp/127.0.0.1:{port}"] }} }}\n'
        )
        emu = Emulator("--zenoh-config", str(port_file), listen=False)
        s = open_session(connect=[f"tcp/127.0.0.1:{port}"])
        try:
            replies = []
            deadline = time.monotonic() + 20
            while not replies and time.monotonic() < deadline:  # until the session is connected
                replies = [r.ok for r in s.get(Keys(emu.namespace).arms_info, timeout=2) if r.ok is not None]
                time.sleep(0.05)
        finally:
            s.close()
        assert len(replies) == 1 and json.loads(replies[0].payload.to_bytes())["namespace"] == emu.namespace
    finally:
        if emu is not None:
            assert emu.stop() == 0

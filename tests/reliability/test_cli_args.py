"""Command-line arguments out of range (issue 7, "Bad input"): every console script, run as a
subprocess with a bad speed, rate, port, URL, endpoint or namespace, exits with code 2, names the
option and what is allowed on stderr, prints no traceback, and starts nothing.

The cases run concurrently (4 at a time) in one module fixture; each is then its own test.
"""

from __future__ import annotations

import concurrent.futures
import os
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MISSION = str(ROOT / "missions" / "takeoff_arms_land.yaml")
BIN = Path(sys.executable).parent
LOG_PLACEHOLDER = "{log}"


@dataclass(frozen=True)
class Case:
    argv: tuple[str, ...]
    expect: tuple[str, ...]  # substrings of stderr: the option and what is allowed

    @property
    def id(self) -> str:
        return " ".join(a if a != MISSION else "MISSION" for a in self.argv)


def C(*argv: str, expect: tuple[str, ...]) -> Case:
    return Case(tuple(argv), expect)


SPEED_SIM = ("--speed", "max or a number 0 < K <= 1000")
SPEED_COMPANION = ("--speed", "(0, 100]")
URL_FORMS = ("Allowed forms: udpin://HOST:PORT",)
ENDPOINT_PORT = ("port 0..65535",)
NAMESPACE = ("--namespace", "letters, digits, '_' or '-'")

CASES = [
    # vehicle-sim: speed, ports, rates, hosts, endpoints, namespace
    *(C("vehicle-sim", "--speed", v, expect=SPEED_SIM) for v in ("0", "nan", "1e9", "abc", "fast")),
    C("vehicle-sim", "--api-remote-port", "0", expect=("--api-remote-port", "1..65535")),
    C("vehicle-sim", "--api-local-port", "70000", expect=("--api-local-port", "0..65535")),
    C("vehicle-sim", "--gcs-local-port", "abc", expect=("Invalid value for '--gcs-local-port'", "valid integer")),
    C("vehicle-sim", "--mocap-rate-hz", "nan", expect=("--mocap-rate-hz", "0 < rate <= 1000 Hz")),
    C("vehicle-sim", "--lockstep-peer-timeout-s", "0", expect=("--lockstep-peer-timeout-s", "0.05..600 s")),
    C("vehicle-sim", "--lockstep-start-timeout-s", "nan", expect=("--lockstep-start-timeout-s", "0.1..86400 s")),
    *(C("vehicle-sim", "--estimator-ready-s", v, expect=("--estimator-ready-s", "0..600 s")) for v in ("nan", "-1", "601")),
    *(C("vehicle-sim", "--lockstep-peers", v, expect=("--lockstep-peers", "letters, digits, '-' or '_'"))
      for v in ("bad name", "companion,", "a/b")),
    C("vehicle-sim", "--bind-host", "300.1.1.1", expect=("--bind-host", "IPv4 address")),
    C("vehicle-sim", "--zenoh-connect", "tcp/127.0.0.1:70000", expect=("--zenoh-connect", *ENDPOINT_PORT)),
    C("vehicle-sim", "--namespace", "a b", expect=NAMESPACE),
    # arms-emulator
    *(C("arms-emulator", "--rate-hz", v, expect=("--rate-hz", "between 1 and 2000")) for v in ("0", "nan", "1e9")),
    C("arms-emulator", "--zenoh-listen", "tcp/127.0.0.1:70000", expect=("--zenoh-listen", *ENDPOINT_PORT)),
    C("arms-emulator", "--zenoh-connect", "http://x", expect=("--zenoh-connect", "PROTO/ADDRESS")),
    C("arms-emulator", "--namespace", "", expect=NAMESPACE),
    # companion sim / run
    *(C("companion", "sim", MISSION, "--speed", v, expect=SPEED_COMPANION) for v in ("0", "nan", "1e9")),
    C("companion", "run", MISSION, "--mavlink", "udpin://0.0.0.0:70000", expect=("port 70000 is out of range (1 to 65535)", *URL_FORMS)),
    C("companion", "run", MISSION, "--mavlink", "bogus", expect=("no scheme", *URL_FORMS)),
    C("companion", "run", MISSION, "--zenoh-connect", "tcp/127.0.0.1:70000", expect=("--zenoh-connect", *ENDPOINT_PORT)),
    C("companion", "run", MISSION, "--namespace", "a b", expect=NAMESPACE),
    # companion status
    C("companion", "status", "--mavlink", "udpout://:14540", expect=("--mavlink", "needs the remote host", *URL_FORMS)),
    *(C("companion", "status", "--mavlink", "udpin://127.0.0.1:9", opt, v, expect=(opt, "positive number of seconds"))
      for opt, v in (("--timeout", "nan"), ("--period", "-1"), ("--duration", "-1"))),
    C("companion", "status", "--mavlink", "udpin://127.0.0.1:9", "--namespace", "x/*", expect=NAMESPACE),
    # companion mission / log
    C("companion", "mission", "check", "/nonexistent/mission.yaml", expect=("/nonexistent/mission.yaml", "cannot read the file")),
    C("companion", "log", "export", LOG_PLACEHOLDER, "--csv", "OUT", "--start", "nan", expect=("--start", "finite log time")),
]


@dataclass
class Outcome:
    returncode: int | None
    stdout: str
    stderr: str


def _run(case: Case, log: Path, out_dir: Path) -> Outcome:
    argv = [str(BIN / case.argv[0]), *(str(log) if a == LOG_PLACEHOLDER else str(out_dir) if a == "OUT" else a for a in case.argv[1:])]
    env = {**os.environ, "COLUMNS": "250", "NO_COLOR": "1", "TERM": "dumb"}
    try:
        r = subprocess.run(argv, capture_output=True, text=True, timeout=60, env=env, stdin=subprocess.DEVNULL)
    except subprocess.TimeoutExpired as exc:  # it accepted the value and started
        return Outcome(None, str(exc.stdout or ""), str(exc.stderr or ""))
    return Outcome(r.returncode, r.stdout, r.stderr)


@pytest.fixture(scope="module")
def outcomes(tmp_path_factory) -> dict[str, Outcome]:
    from companion.flightlog.writer import FlightLogWriter

    tmp = tmp_path_factory.mktemp("cli")
    log = tmp / "tiny.mcap"
    w = FlightLogWriter(log, background_flush=False)
    w.event(0.0, "a log for the option tests", code="vehicle.state")
    w.close()
    with concurrent.futures.ThreadPoolExecutor(max_workers=4) as pool:
        futures = {c.id: pool.submit(_run, c, log, tmp / "csv") for c in CASES}
        return {k: f.result() for k, f in futures.items()}


def test_the_cases_cover_every_program_and_subcommand() -> None:
    programs = {(c.argv[0], c.argv[1] if c.argv[0] == "companion" else "") for c in CASES}
    assert programs == {("vehicle-sim", ""), ("arms-emulator", ""), ("companion", "sim"), ("companion", "run"),
                        ("companion", "status"), ("companion", "mission"), ("companion", "log")}
    assert len({c.id for c in CASES}) == len(CASES) >= 30


@pytest.mark.parametrize("case", CASES, ids=[c.id for c in CASES])
def test_bad_argument_exits_2_with_a_clear_message(case: Case, outcomes: dict[str, Outcome]) -> None:
    o = outcomes[case.id]
    assert o.returncode is not None, f"{case.id}: accepted and kept running; stdout: {o.stdout[-300:]}"
    text = o.stderr + o.stdout
    assert "Traceback" not in text, f"{case.id}: traceback:\n{text}"
    assert o.returncode == 2, f"{case.id}: exit code {o.returncode}, expected 2:\n{text}"
    for want in case.expect:
        assert want in o.stderr, f"{case.id}: stderr does not say {want!r}:\n{o.stderr}"
    assert "ready" not in o.stdout, f"{case.id}: the program started:\n{o.stdout}"

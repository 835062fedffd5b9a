"""docker/compose.yaml and docker/Dockerfile checked against the project's real entry points.

There is no Docker engine here, so the compose file is parsed (PyYAML) and every service command
is checked: the program is one of the console scripts of pyproject.toml, every option it uses is
in that program's ``--help`` (run as a subprocess), the whole command parses with the program's own
Click command (types and all), and the ports, hosts and endpoints agree with the CLI defaults and
between services.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import pytest
import typer
import yaml

from aerial_interfaces.bus import DEFAULT_ARMS_ENDPOINT, validate_endpoint, validate_namespace
from companion.link import parse_link_url

ROOT = Path(__file__).resolve().parents[2]
COMPOSE = ROOT / "docker" / "compose.yaml"
DOCKERFILE = ROOT / "docker" / "Dockerfile"
APP_DIR = "/app"  # WORKDIR of the image: the repository's files are laid out under it

OUR_SERVICES = ("arms-emulator", "vehicle-sim", "companion")


def _click_command(script: str) -> Any:
    if script == "vehicle-sim":
        from vehicle_sim.cli import app
    elif script == "arms-emulator":
        from arms.cli import app
    elif script == "companion":
        from companion.cli import app
    else:
        raise AssertionError(f"unknown console script {script!r}")
    return typer.main.get_command(app)


def _leaf(script: str, args: list[str]) -> tuple[Any, list[str], list[str]]:
    """The Click command (Typer's) a command line reaches, the sub-command path, the rest."""
    cmd = _click_command(script)
    path: list[str] = []
    rest = list(args)
    while hasattr(cmd, "commands"):  # a group
        assert rest, f"{script}: no sub-command given"
        sub = cmd.commands.get(rest[0])
        assert sub is not None, f"{script}: no sub-command {rest[0]!r}"
        path.append(rest.pop(0))
        cmd = sub
    return cmd, path, rest


def _parse(script: str, args: list[str]) -> dict[str, Any]:
    """Parse a command line with the program's own Click command (nothing runs)."""
    cmd, path, rest = _leaf(script, args)
    ctx = cmd.make_context(" ".join([script, *path]), rest)
    return ctx.params


def _defaults(script: str, subcommand: list[str]) -> dict[str, Any]:
    cmd, _, _ = _leaf(script, subcommand)
    return {p.name: p.default for p in cmd.params}


_help_cache: dict[tuple[str, ...], str] = {}


def _help_text(script: str, path: list[str]) -> str:
    key = (script, *path)
    if key not in _help_cache:
        exe = Path(sys.executable).with_name(script)
        env = {**os.environ, "COLUMNS": "300", "NO_COLOR": "1", "TERM": "dumb"}
        out = subprocess.run([str(exe), *path, "--help"], capture_output=True, text=True, env=env, timeout=60)
        assert out.returncode == 0, f"{script} {' '.join(path)} --help failed: {out.stderr}"
        _help_cache[key] = out.stdout
    return _help_cache[key]


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    return yaml.safe_load(COMPOSE.read_text())


@pytest.fixture(scope="module")
def pyproject() -> dict[str, Any]:
    return tomllib.loads((ROOT / "pyproject.toml").read_text())


def _command(compose: dict[str, Any], service: str) -> list[str]:
    cmd = compose["services"][service]["command"]
    assert isinstance(cmd, list) and all(isinstance(a, str) for a in cmd), (
        f"{service}: command must be an exec-form list of strings, got {cmd!r}"
    )
    return cmd


def _port_of(endpoint: str) -> int:
    return int(endpoint.rsplit(":", 1)[1])


def _host_of(endpoint: str) -> str:
    return endpoint.split("/", 1)[1].rsplit(":", 1)[0]


def test_services_use_the_project_image_and_its_console_scripts(compose, pyproject) -> None:
    scripts = pyproject["project"]["scripts"]
    assert set(scripts) == {"companion", "vehicle-sim", "arms-emulator"}
    services = compose["services"]
    assert set(OUR_SERVICES) <= set(services)
    for name in (*OUR_SERVICES, "companion-px4"):
        svc = services[name]
        assert svc["build"]["context"] == ".."
        assert (COMPOSE.parent / svc["build"]["context"] / svc["build"]["dockerfile"]).resolve() == DOCKERFILE
        assert svc["image"] == services["companion"]["image"]
        assert _command(compose, name)[0] in scripts, f"{name}: {svc['command'][0]!r} is not a console script"
    # The default three run without a profile, on one network.
    for name in OUR_SERVICES:
        assert "profiles" not in services[name], f"{name} must start with a plain `up`"
        assert services[name]["networks"] == ["aerial"]
    assert compose["networks"]["aerial"]["driver"] == "bridge"


@pytest.mark.parametrize("service", [*OUR_SERVICES, "companion-px4"])
def test_every_option_exists_in_the_programs_help_and_parses(compose, service: str) -> None:
    script, *args = _command(compose, service)
    _, path, rest = _leaf(script, args)
    help_text = _help_text(script, path)
    offered = set(re.findall(r"(?<![\w-])--[a-z][a-z0-9-]*", help_text))
    used = {a.split("=", 1)[0] for a in rest if a.startswith("--")}
    assert used, f"{service}: no options at all?"
    missing = used - offered
    assert not missing, f"{service}: {script} {' '.join(path)} has no option {sorted(missing)} (its --help offers {sorted(offered)})"
    _parse(script, args)  # raises click.UsageError / BadParameter on a wrong type or value


def test_arm_bus_endpoints_agree(compose) -> None:
    arms = _parse("arms-emulator", _command(compose, "arms-emulator")[1:])
    sim = _parse("vehicle-sim", _command(compose, "vehicle-sim")[1:])
    comp = _parse("companion", _command(compose, "companion")[1:])
    default_port = _port_of(DEFAULT_ARMS_ENDPOINT)
    # The emulator listens on every interface of its container, on the CLIs' default port.
    assert arms["zenoh_listen"] == [f"tcp/0.0.0.0:{default_port}"]
    validate_endpoint(arms["zenoh_listen"][0], "--zenoh-listen")
    for params, who in ((sim, "vehicle-sim"), (comp, "companion")):
        assert params["zenoh_connect"] == [f"tcp/arms-emulator:{default_port}"], who
        validate_endpoint(params["zenoh_connect"][0], "--zenoh-connect")
        assert _host_of(params["zenoh_connect"][0]) in compose["services"]
    # One namespace everywhere, and a valid one.
    namespaces = {arms["namespace"], sim["namespace"], comp["namespace"]}
    assert namespaces == {"uav1"}
    validate_namespace("uav1")
    assert _defaults("arms-emulator", [])["namespace"] == "uav1"


def test_mavlink_ports_agree_with_the_cli_defaults(compose) -> None:
    sim = _parse("vehicle-sim", _command(compose, "vehicle-sim")[1:])
    comp = _parse("companion", _command(compose, "companion")[1:])
    sim_defaults = _defaults("vehicle-sim", [])
    # The simulator's sockets are reachable from the other containers, on PX4 SITL's ports.
    assert sim["bind_host"] == "0.0.0.0" and sim_defaults["bind_host"] == "127.0.0.1"
    for opt in ("api_local_port", "api_remote_port", "gcs_local_port", "gcs_remote_port"):
        assert sim[opt] == sim_defaults[opt], f"vehicle-sim --{opt.replace('_', '-')}"
    assert (sim["api_local_port"], sim["api_remote_port"], sim["gcs_local_port"]) == (14580, 14540, 18570)
    assert float(sim["speed"]) == 1.0 and not sim["no_zenoh"] and not sim["no_gcs_link"]
    # It sends the API link to the companion service, where the companion listens.
    assert sim["api_remote_host"] == "companion"
    url = parse_link_url(comp["mavlink"])
    assert (url.scheme, url.host, url.port) == ("udpin", "0.0.0.0", sim["api_remote_port"])
    assert sim["gcs_remote_host"] == "host.docker.internal"
    assert "host.docker.internal:host-gateway" in compose["services"]["vehicle-sim"]["extra_hosts"]


def test_published_ports_are_on_host_loopback_and_match_the_programs(compose) -> None:
    services = compose["services"]
    arms = _parse("arms-emulator", _command(compose, "arms-emulator")[1:])
    sim = _parse("vehicle-sim", _command(compose, "vehicle-sim")[1:])
    expected = {
        "arms-emulator": {(_port_of(arms["zenoh_listen"][0]), "tcp")},
        "vehicle-sim": {(sim["gcs_local_port"], "udp")},
        "companion": set(),
    }
    for name, want in expected.items():
        got = set()
        for spec in services[name].get("ports", []):
            host_ip, host_port, rest = spec.split(":")
            container_port, proto = rest.split("/")
            assert host_ip == "127.0.0.1", f"{name}: {spec} publishes on every host interface"
            assert host_port == container_port
            got.add((int(container_port), proto))
        assert got == want, name


def test_companion_flies_a_valid_mission_and_logs_to_a_volume(compose) -> None:
    from companion.missions import load_mission

    for name in ("companion", "companion-px4"):
        svc = compose["services"][name]
        params = _parse("companion", _command(compose, name)[1:])
        mission_path = ROOT / params["mission_file"]  # relative to WORKDIR /app = the repo root
        assert mission_path.is_file(), f"{name}: {params['mission_file']} is not in the repository"
        mission = load_mission(mission_path)
        assert mission.platform == "aerial_dual_arm"
        assert mission.connection.namespace == params["namespace"]
        assert params["live"] is False  # no TTY in a container
        mounts = {v.split(":", 1)[1]: v.split(":", 1)[0] for v in svc["volumes"]}
        assert str(params["log"].parent) in mounts and mounts[str(params["log"].parent)] in compose["volumes"]
        assert svc["depends_on"][0] == "arms-emulator"


def test_px4_sitl_profile_points_the_companion_at_px4(compose) -> None:
    services = compose["services"]
    px4 = services["px4-sitl"]
    assert px4["image"].startswith("px4io/px4-sitl:")
    assert px4["profiles"] == ["px4-sitl"] and px4["networks"] == ["aerial"]
    comp = services["companion-px4"]
    assert comp["profiles"] == ["px4-sitl"]
    # PX4 SITL's API instance sends to 127.0.0.1:14540 (its fixed target): share its network
    # namespace and listen there.
    assert comp["network_mode"] == "service:px4-sitl" and "networks" not in comp
    params = _parse("companion", _command(compose, "companion-px4")[1:])
    url = parse_link_url(params["mavlink"])
    assert (url.scheme, url.host, url.port) == ("udpin", "127.0.0.1", 14540)
    assert params["zenoh_connect"] == _parse("companion", _command(compose, "companion")[1:])["zenoh_connect"]
    assert "px4-sitl" in comp["depends_on"]


def _dockerfile_instructions() -> list[tuple[str, str]]:
    text = DOCKERFILE.read_text().replace("\\\n", " ")
    out = []
    for line in text.splitlines():
        line = line.strip()
        if line and not line.startswith("#"):
            word, _, rest = line.partition(" ")
            out.append((word.upper(), rest.strip()))
    return out


def test_dockerfile_installs_the_project_and_exposes_the_ports(compose, pyproject) -> None:
    instr = _dockerfile_instructions()
    assert instr[0] == ("FROM", "python:3.11-slim")
    assert ("WORKDIR", APP_DIR) in instr
    copied = {p for word, rest in instr if word == "COPY" for p in rest.split()[:-1]}
    for pkg in ("arms", "companion", "vehicle_sim"):
        assert pkg in copied, f"the image must COPY the {pkg} package"
        assert any(pkg.startswith(inc.rstrip("*")) for inc in pyproject["tool"]["setuptools"]["packages"]["find"]["include"])
    assert {"pyproject.toml", "README.md", "missions"} <= copied
    runs = " && ".join(rest for word, rest in instr if word == "RUN")
    assert re.search(r"pip install \.(\s|$)", runs), "the image must pip install the project"
    for script in pyproject["project"]["scripts"]:
        assert f"{script} --help" in runs, f"the build must smoke-test the {script} entry point"
    exposed = {p for word, rest in instr if word == "EXPOSE" for p in rest.split()}
    sim = _parse("vehicle-sim", _command(compose, "vehicle-sim")[1:])
    arms = _parse("arms-emulator", _command(compose, "arms-emulator")[1:])
    comp = _parse("companion", _command(compose, "companion")[1:])
    want = {
        f"{_port_of(arms['zenoh_listen'][0])}/tcp",
        f"{parse_link_url(comp['mavlink']).port}/udp",
        f"{sim['api_local_port']}/udp",
        f"{sim['gcs_local_port']}/udp",
    }
    assert exposed == want
    assert any(word == "USER" and rest != "root" for word, rest in instr)

"""`companion sim` and `companion run`: fly a mission, on the embedded default or on endpoints
that already run (another simulator, PX4 SITL, a real vehicle).

`companion sim MISSION.yaml` starts `arms-emulator` and `vehicle-sim` as separate processes on
loopback (real UDP for MAVLink, real Zenoh over TCP), on free ports, flies the mission, stops
them and prints a summary. A Movo mission runs on the in-process kinematic simulation instead
(the Movo is not a MAVLink vehicle). Exit codes: 0 the mission succeeded, 1 it did not (a
failsafe, a safety violation, a timeout, a tracking criterion missed), 2 bad input (the mission
or an option).

MAVLink 2 signing: ``--signing-key-file FILE`` (or ``$MAVLINK_SIGNING_KEY`` when no file is
given; 64 hex characters, never on the command line) makes the companion sign what it sends and
reject unsigned or wrongly signed frames; `companion sim` hands the key to the vehicle-sim it
starts through that environment variable, never through its arguments.
"""

from __future__ import annotations

import datetime as _dt
import gc
import math
import signal
import threading
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.live import Live
from rich.table import Table

from companion.missions import MissionError, load_mission

console = Console(stderr=True)

__all__ = ["sim", "run", "default_log_path"]


def default_log_path(mission_name: str) -> Path:
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    return Path("flight-logs") / f"{mission_name}-{stamp}.mcap"


def _load(mission_file: Path) -> tuple[Any, str]:
    try:
        mission = load_mission(mission_file)
    except MissionError as e:
        for issue in e.issues:
            typer.echo(str(issue), err=True)
        typer.echo(f"{mission_file}: the mission is not valid; nothing was flown", err=True)
        raise typer.Exit(2) from None
    return mission, mission_file.read_text(encoding="utf-8")


SigningKeyOption = Annotated[
    Path | None,
    typer.Option("--signing-key-file", metavar="FILE", help="MAVLink 2 signing key: a file holding 64 hex characters (32 bytes). Default: $MAVLINK_SIGNING_KEY if set, else signing off."),
]


def signing_from_cli(key_file: Path | None, prog: str) -> tuple[Any, Any]:
    """(SigningConfig or None, LoadedKey or None) of ``--signing-key-file`` / the environment;
    a bad key prints the reason (never the key) and exits with code 2."""
    from aerial_interfaces.signing_key import SigningKeyError, load_signing_key
    from companion.link import SigningConfig

    try:
        loaded = load_signing_key(key_file)
    except SigningKeyError as exc:
        typer.echo(f"{prog}: error: {exc}", err=True)
        raise typer.Exit(2) from None
    if loaded is None:
        return None, None
    return SigningConfig(secret_key=loaded.key), loaded


def _check_speed(text: str) -> float | None:
    """``--speed``: ``max`` (as fast as the processes allow: None) or a real-time factor K in
    (0, 100] (in lockstep an upper bound)."""
    if text.strip().lower() == "max":
        return None
    try:
        speed = float(text)
    except ValueError:
        speed = math.nan
    if not (math.isfinite(speed) and 0 < speed <= 100):
        typer.echo(f"--speed {text}: must be 'max' or a real-time factor in (0, 100]", err=True)
        raise typer.Exit(2)
    return speed


class _LiveStatus:
    """A one-line live status (phase, sim time, margin, active set) while flying."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled and console.is_terminal
        self.info: dict[str, Any] = {}
        self.live: Live | None = None

    def __call__(self, info: dict[str, Any]) -> None:
        self.info = info
        if self.live is not None:
            self.live.update(self._render())

    def _render(self) -> Table:
        t = Table.grid(padding=(0, 2))
        i = self.info
        active = ", ".join(i.get("active", [])) or "-"
        margin = i.get("margin", math.inf)
        t.add_row(
            f"[bold]{i.get('phase', '')}[/]",
            f"t = {i.get('t', 0.0):7.2f} s",
            f"min safety margin {margin:.3f}" if math.isfinite(margin) else "",
            f"active: {active}",
        )
        return t

    def __enter__(self) -> _LiveStatus:
        if self.enabled:
            self.live = Live(self._render(), console=console, refresh_per_second=4, transient=True)
            self.live.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        if self.live is not None:
            self.live.__exit__(None, None, None)


def _print_result(result: Any) -> None:
    for line in result.summary_lines():
        typer.echo(line)


def _install_sigint(stop: threading.Event) -> None:
    def handler(signum: int, _frame: Any) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        stop.set()
        console.print("[yellow]stopping: landing the vehicle (Ctrl-C again to abort)[/]")

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def fly_aerial(
    mission: Any,
    text: str,
    mission_file: Path,
    log: Path,
    *,
    mavlink_url: str,
    zenoh_connect: list[str],
    zenoh_config: Path | None,
    namespace: str,
    live: bool,
    extra_options: dict[str, Any] | None = None,
) -> Any:
    from companion.control.aerial import AerialOptions, AerialRunner

    opts = AerialOptions(
        mavlink_url=mavlink_url,
        zenoh_connect=zenoh_connect,
        zenoh_config=str(zenoh_config) if zenoh_config else None,
        namespace=namespace,
        **(extra_options or {}),
    )
    _install_sigint(opts.stop_event)
    status = _LiveStatus(live)
    runner = AerialRunner(mission, text, str(mission_file), log, opts, on_status=status)
    # The IK is built and compiled (numba) now, before anything flies; what that leaves behind is
    # collected and the survivors moved out of the collector's reach, so that no full collection
    # of them (0.15-0.25 s holding the GIL after a cold compile) falls inside the flight.
    gc.collect()
    gc.freeze()
    with status:
        return runner.run()


def sim(
    mission_file: Annotated[Path, typer.Argument(help="mission YAML file", metavar="MISSION.yaml")],
    speed: Annotated[str, typer.Option(help="real-time factor of the simulation: 'max' (as fast as the processes allow) or K, 0 < K <= 100 (in lockstep an upper bound)")] = "1",
    log: Annotated[Path | None, typer.Option(help="flight log (MCAP); default flight-logs/<mission>-<time>.mcap")] = None,
    seed: Annotated[int, typer.Option(help="seed of the simulator's noise")] = 0,
    sim_arg: Annotated[
        list[str] | None,
        typer.Option("--sim-arg", help="extra option passed to vehicle-sim (repeatable), e.g. --sim-arg=--mocap-blackout=20:3"),
    ] = None,
    arms_arg: Annotated[list[str] | None, typer.Option("--arms-arg", help="extra option passed to arms-emulator (repeatable)")] = None,
    live: Annotated[bool, typer.Option(help="live status line while flying")] = True,
    lockstep: Annotated[bool, typer.Option("--lockstep/--no-lockstep", help="deterministic lockstep (the default): the simulator, the arm emulator and the companion take every 10 ms tick in turn, so the same mission and --seed give the same log at any --speed and load; --no-lockstep paces the simulator on the wall clock and lets the companion keep up as it can")] = True,
    signing_key_file: SigningKeyOption = None,
) -> None:
    """Fly MISSION on the embedded simulation: vehicle-sim and arms-emulator as separate processes
    on loopback (real UDP and Zenoh); exit 0 when the mission succeeded, 1 when it did not."""
    speed_k = _check_speed(speed)
    signing, loaded_key = signing_from_cli(signing_key_file, "companion sim")
    mission, text = _load(mission_file)
    log = log or default_log_path(mission.name)
    if mission.platform == "movo":
        from companion.control.runner import run_movo_mission

        result = run_movo_mission(mission, text, str(mission_file), log, speed=None if speed_k in (None, 1.0) else speed_k)
        _print_result(result)
        raise typer.Exit(0 if result.success else 1)

    from companion.control.procs import ManagedProcess, ProcessGroup, console_script, free_port

    ns = mission.connection.namespace
    zport = free_port()
    endpoint = f"tcp/127.0.0.1:{zport}"
    import socket

    api_local = free_port(socket.SOCK_DGRAM)
    api_remote = free_port(socket.SOCK_DGRAM)
    logdir = log.parent / f"{log.stem}-processes"
    arms_argv = console_script("arms-emulator") + ["--zenoh-listen", endpoint, "--namespace", ns] + (
        ["--lockstep"] if lockstep else []) + list(arms_arg or [])
    sim_argv = console_script("vehicle-sim") + [
        "--speed", "max" if speed_k is None else f"{speed_k:g}", "--seed", str(seed), "--namespace", ns,
        "--zenoh-connect", endpoint,
        "--api-local-port", str(api_local), "--api-remote-port", str(api_remote), "--no-gcs-link",
    ] + (["--lockstep", "--lockstep-peers", "companion,arms-emulator"] if lockstep else []) + list(sim_arg or [])
    with ProcessGroup() as group:
        group.add(ManagedProcess("arms-emulator", arms_argv, logdir / "arms-emulator.log"))
        from aerial_interfaces.signing_key import ENV_VAR

        sim_env = None if loaded_key is None else {ENV_VAR: loaded_key.key.hex()}
        group.add(ManagedProcess("vehicle-sim", sim_argv, logdir / "vehicle-sim.log"), env=sim_env)
        console.print(f"[dim]vehicle-sim (x{speed}{', lockstep' if lockstep else ', free-running'}) and arms-emulator on {endpoint}; "
                      f"MAVLink udpin://127.0.0.1:{api_remote}[/]")
        result = fly_aerial(
            mission, text, mission_file, log,
            mavlink_url=f"udpin://127.0.0.1:{api_remote}", zenoh_connect=[endpoint], zenoh_config=None,
            namespace=ns, live=live, extra_options={"signing": signing},
        )
        dead = group.check_alive()
        for p in group.processes:
            if p.name in dead:
                console.print(f"[red]{p.name} exited early[/]; its last output:\n{p.tail()}")
    _print_result(result)
    raise typer.Exit(0 if result.success else 1)


def run(
    mission_file: Annotated[Path, typer.Argument(help="mission YAML file", metavar="MISSION.yaml")],
    mavlink: Annotated[str | None, typer.Option("--mavlink", help="MAVSDK-style URL, e.g. udpin://0.0.0.0:14540 (default: the mission's)")] = None,
    zenoh_connect: Annotated[list[str] | None, typer.Option("--zenoh-connect", help="Zenoh endpoint of the arm bus (repeatable)")] = None,
    zenoh_config: Annotated[Path | None, typer.Option("--zenoh-config", help="Zenoh JSON5 configuration file")] = None,
    namespace: Annotated[str | None, typer.Option(help="vehicle namespace (default: the mission's)")] = None,
    log: Annotated[Path | None, typer.Option(help="flight log (MCAP)")] = None,
    resume: Annotated[bool, typer.Option(help="take over a vehicle that is already flying (skip the take-off)")] = False,
    live: Annotated[bool, typer.Option(help="live status line while flying")] = True,
    signing_key_file: SigningKeyOption = None,
) -> None:
    """Fly MISSION against endpoints that already run (another simulator, PX4 SITL, a vehicle).
    A vehicle that is already armed is left alone unless --resume is given."""
    from aerial_interfaces.bus import BusConfigError, validate_endpoint, validate_namespace
    from companion.link import LinkUrlError, parse_link_url

    signing, _ = signing_from_cli(signing_key_file, "companion run")
    mission, text = _load(mission_file)
    url = mavlink or mission.connection.mavlink_url
    try:
        parse_link_url(url)
        eps = list(zenoh_connect or ([mission.connection.zenoh_connect] if mission.connection.zenoh_connect else ["tcp/127.0.0.1:7447"]))
        for ep in eps:
            validate_endpoint(ep, "--zenoh-connect")
        ns = validate_namespace(namespace or mission.connection.namespace)
        if zenoh_config is not None:
            from aerial_interfaces.bus import build_config

            build_config(connect=eps, config_file=zenoh_config)  # the file exists and parses
    except (LinkUrlError, BusConfigError) as exc:
        typer.echo(str(exc), err=True)
        raise typer.Exit(2) from None
    if mission.platform != "aerial_dual_arm":
        typer.echo(f"{mission_file}: platform {mission.platform!r} has no MAVLink vehicle; use `companion sim`", err=True)
        raise typer.Exit(2)
    log = log or default_log_path(mission.name)
    result = fly_aerial(mission, text, mission_file, log, mavlink_url=url, zenoh_connect=eps,
                        zenoh_config=zenoh_config, namespace=ns, live=live, extra_options={"resume": resume, "signing": signing})
    _print_result(result)
    raise typer.Exit(0 if result.success else 1)

"""``vehicle-sim``: the PX4-style hexarotor simulator as its own process.

With no arguments it starts on the ground, disarmed, serving MAVLink like PX4 SITL (API link
127.0.0.1:14580 -> 14540, GCS link 127.0.0.1:18570 -> 14550), in real time, and joins Zenoh by
connecting to tcp/127.0.0.1:7447 (where the arm emulator listens), retrying until it is there.
Bad arguments give a message naming the option and exit code 2; SIGTERM and SIGINT stop it
cleanly (exit code 0).

MAVLink 2 signing: ``--signing-key-file FILE`` (or the environment variable
``MAVLINK_SIGNING_KEY`` when no file is given) holds the 32-byte key as 64 hex characters; the key
is never accepted on the command line nor printed. With a key the simulator signs what it sends
and accepts only correctly signed frames (:mod:`vehicle_sim.mavlink_signing`).

Counters: SIGUSR1 prints one line ``vehicle-sim: stats {JSON}`` with every counter of
:meth:`SimServer.stats` (frames dropped by reason, signing rejections...); the same line is
printed when the simulator stops.
"""

from __future__ import annotations

import json
import math
import re
import signal
import sys
from typing import Annotated

import typer

from aerial_interfaces.bus import DEFAULT_ARMS_ENDPOINT, DEFAULT_NAMESPACE, BusConfigError

app = typer.Typer(
    add_completion=False,
    pretty_exceptions_enable=False,
    help="PX4-style hexarotor simulator with the dual arm, served over MAVLink like PX4 SITL.",
)


def _usage_error(message: str) -> None:
    typer.echo(f"vehicle-sim: error: {message}", err=True)
    raise typer.Exit(2)


_HOSTNAME_RE = re.compile(r"^(?=.{1,253}$)[A-Za-z0-9](?:[A-Za-z0-9\-]{0,61}[A-Za-z0-9])?"
                          r"(?:\.[A-Za-z0-9](?:[A-Za-z0-9\-]{0,61}[A-Za-z0-9])?)*$")


def _check_host(option: str, host: str) -> None:
    """An IPv4 address or a host name (the MAVLink sockets are IPv4)."""
    parts = host.split(".")
    if all(p.isdigit() for p in parts):
        if len(parts) == 4 and all(int(p) <= 255 for p in parts):
            return
    elif _HOSTNAME_RE.match(host):
        return
    _usage_error(f"{option} {host!r} is invalid: expected an IPv4 address (e.g. 127.0.0.1) or a host name")


def _check_port(option: str, port: int, allow_zero: bool = True) -> None:
    lo = 0 if allow_zero else 1
    if not lo <= port <= 65535:
        _usage_error(f"{option} {port} is invalid: expected a UDP port {lo}..65535")


def _parse_speed(text: str) -> float | None:
    """``--speed``: ``max`` (None: as fast as possible) or a real-time factor 0 < K <= 1000."""
    if text.strip().lower() == "max":
        return None
    try:
        k = float(text)
    except ValueError:
        k = math.nan
    if not (math.isfinite(k) and 0 < k <= 1000):
        _usage_error(f"--speed {text!r} is invalid: expected max or a number 0 < K <= 1000")
    return k


_PEER_RE = re.compile(r"^[A-Za-z0-9_-]+$")


def _parse_peers(values: list[str]) -> tuple[str, ...]:
    """``--lockstep-peers NAME[,NAME...]`` (repeatable): the names, in order, without repeats."""
    out: list[str] = []
    for value in values:
        for name in value.split(","):
            name = name.strip()
            if not _PEER_RE.match(name):
                _usage_error(f"--lockstep-peers {value!r} is invalid: expected peer names of "
                             "letters, digits, '-' or '_' separated by commas (e.g. companion,arms-emulator)")
            if name not in out:
                out.append(name)
    return tuple(out)


@app.command()
def simulate(
    speed: Annotated[str, typer.Option("--speed", metavar="K|max", help="Real-time factor K: the simulation runs K times faster than real time (0 < K <= 1000); max: as fast as it can. With --lockstep an upper bound.")] = "1",
    seed: Annotated[int, typer.Option("--seed", help="Seed of every noise source (sensors, mocap).")] = 0,
    namespace: Annotated[str, typer.Option("--namespace", help="Vehicle namespace prefixing every Zenoh key.")] = DEFAULT_NAMESPACE,
    zenoh_listen: Annotated[
        list[str] | None,
        typer.Option("--zenoh-listen", metavar="ENDPOINT", help="Zenoh endpoint to listen on (repeatable)."),
    ] = None,
    zenoh_connect: Annotated[
        list[str] | None,
        typer.Option("--zenoh-connect", metavar="ENDPOINT", help=f"Zenoh endpoint to connect to (repeatable, retried until reachable). Default {DEFAULT_ARMS_ENDPOINT} when no Zenoh option is given."),
    ] = None,
    zenoh_config: Annotated[
        str | None, typer.Option("--zenoh-config", metavar="FILE", help="Zenoh JSON5 configuration file.")
    ] = None,
    no_zenoh: Annotated[bool, typer.Option("--no-zenoh", help="Run without Zenoh (no clock, mocap or arm coupling).")] = False,
    bind_host: Annotated[str, typer.Option("--bind-host", help="Local address of both MAVLink sockets.")] = "127.0.0.1",
    api_local_port: Annotated[int, typer.Option("--api-local-port", help="API/offboard link: local UDP port it sends from and receives on (PX4 SITL: 14580).")] = 14580,
    api_remote_host: Annotated[str, typer.Option("--api-remote-host", help="API link: address it sends to until a client talks to it.")] = "127.0.0.1",
    api_remote_port: Annotated[int, typer.Option("--api-remote-port", help="API link: UDP port it sends to (MAVSDK listens with udpin://0.0.0.0:14540).")] = 14540,
    gcs_local_port: Annotated[int, typer.Option("--gcs-local-port", help="GCS link: local UDP port (PX4 SITL: 18570).")] = 18570,
    gcs_remote_host: Annotated[str, typer.Option("--gcs-remote-host", help="GCS link: address it sends to.")] = "127.0.0.1",
    gcs_remote_port: Annotated[int, typer.Option("--gcs-remote-port", help="GCS link: UDP port it sends to (QGroundControl: 14550).")] = 14550,
    no_gcs_link: Annotated[bool, typer.Option("--no-gcs-link", help="Serve the API link only.")] = False,
    mocap_rate_hz: Annotated[float, typer.Option("--mocap-rate-hz", help="Motion-capture rate [Hz of sim time].")] = 100.0,
    mocap_noise_m: Annotated[float, typer.Option("--mocap-noise-m", help="Motion-capture position noise, standard deviation [m].")] = 0.0005,
    mocap_noise_rad: Annotated[float, typer.Option("--mocap-noise-rad", help="Motion-capture attitude noise, standard deviation [rad].")] = 0.001,
    mocap_latency_s: Annotated[float, typer.Option("--mocap-latency-s", help="Motion-capture latency from capture to publication [s of sim time].")] = 0.005,
    mocap_dropout_prob: Annotated[float, typer.Option("--mocap-dropout-prob", help="Probability that a motion-capture sample is lost (0..1).")] = 0.0,
    mocap_blackout: Annotated[
        list[str] | None,
        typer.Option("--mocap-blackout", metavar="START_S:DURATION_S", help="No motion capture from START_S for DURATION_S seconds of sim time (repeatable)."),
    ] = None,
    chunk_steps: Annotated[
        int | None, typer.Option("--chunk-steps", help="Paced chunk length in 2 ms loop steps (default: adapts to --speed so that a chunk lasts at least 1 ms of wall time; see vehicle_sim.server).")
    ] = None,
    estimator_ready_s: Annotated[
        float, typer.Option("--estimator-ready-s", help="Sim time after boot before the estimator is ready [s]: arming is refused until then ('Preflight Fail: ekf2 not ready'), as PX4's EKF2 while it aligns. 0..600.")
    ] = 1.0,
    duration_s: Annotated[
        float | None, typer.Option("--duration-s", help="Stop after this much sim time [s] (default: run until SIGTERM/SIGINT).")
    ] = None,
    lockstep: Annotated[
        bool, typer.Option("--lockstep", help="Turn-based lockstep (aerial_interfaces.lockstep): the simulation advances in 10 ms ticks and passes a tick only when every live peer (the companion, the arm emulator, holding a Zenoh liveliness token) has acknowledged it and what it sent for it has arrived, so every run sees the same inputs at the same sim times. --speed becomes an upper bound; with no peer it runs freely.")
    ] = False,
    lockstep_peers: Annotated[
        list[str] | None,
        typer.Option("--lockstep-peers", metavar="NAME[,NAME...]", help="With --lockstep: the peers to wait for before stepping past sim time 0 (their acknowledgement of tick 0; names of letters, digits, '-', '_'; e.g. companion,arms-emulator)."),
    ] = None,
    lockstep_start_timeout_s: Annotated[
        float, typer.Option("--lockstep-start-timeout-s", help="With --lockstep-peers: exit 1 naming the missing peers when they have not acknowledged sim time 0 after this long [wall s] (0.1..86400).")
    ] = 60.0,
    lockstep_peer_timeout_s: Annotated[
        float, typer.Option("--lockstep-peer-timeout-s", help="With --lockstep: a live peer that has not acknowledged the tick for this long [wall s] is left behind until it acknowledges again (a backstop: a killed peer's liveliness token goes at once) (0.05..600).")
    ] = 10.0,
    signing_key_file: Annotated[
        str | None,
        typer.Option("--signing-key-file", metavar="FILE", help="MAVLink 2 signing key: a file holding 64 hex characters (32 bytes). Default: the environment variable MAVLINK_SIGNING_KEY if set, else signing off."),
    ] = None,
) -> None:
    """Simulate the hexarotor with the dual arm behind MAVLink (UDP) and Zenoh."""
    from aerial_interfaces.signing_key import SigningKeyError, load_signing_key
    from vehicle_sim.mavlink_server import default_links
    from vehicle_sim.mocap import MocapConfig, MocapConfigError, parse_blackout
    from vehicle_sim.server import LockstepStartTimeout, ServerConfig, SimServer

    try:
        signing = load_signing_key(signing_key_file)
    except SigningKeyError as exc:
        _usage_error(str(exc))
        return
    speed_k = _parse_speed(speed)
    if not (math.isfinite(lockstep_peer_timeout_s) and 0.05 <= lockstep_peer_timeout_s <= 600):
        _usage_error(f"--lockstep-peer-timeout-s {lockstep_peer_timeout_s} is invalid: expected 0.05..600 s")
    if not (math.isfinite(lockstep_start_timeout_s) and 0.1 <= lockstep_start_timeout_s <= 86400):
        _usage_error(f"--lockstep-start-timeout-s {lockstep_start_timeout_s} is invalid: expected 0.1..86400 s")
    peers = _parse_peers(lockstep_peers or [])
    if chunk_steps is not None and not 1 <= chunk_steps <= 1000:
        _usage_error(f"--chunk-steps {chunk_steps} is invalid: expected 1..1000")
    for option, port in (("--api-local-port", api_local_port), ("--gcs-local-port", gcs_local_port)):
        _check_port(option, port)
    for option, port in (("--api-remote-port", api_remote_port), ("--gcs-remote-port", gcs_remote_port)):
        _check_port(option, port, allow_zero=False)
    for option, host in (("--bind-host", bind_host), ("--api-remote-host", api_remote_host),
                         ("--gcs-remote-host", gcs_remote_host)):
        _check_host(option, host)
    try:
        mocap = MocapConfig(
            rate_hz=mocap_rate_hz,
            noise_m=mocap_noise_m,
            noise_rad=mocap_noise_rad,
            latency_s=mocap_latency_s,
            dropout_prob=mocap_dropout_prob,
            blackouts=tuple(parse_blackout(b) for b in (mocap_blackout or [])),
        )
    except MocapConfigError as exc:
        _usage_error(str(exc))
        return
    if zenoh_listen or zenoh_connect or zenoh_config:
        connect = tuple(zenoh_connect or ())
    else:
        connect = (DEFAULT_ARMS_ENDPOINT,)
    links = default_links(
        bind_host=bind_host,
        api_local_port=api_local_port,
        api_remote_host=api_remote_host,
        api_remote_port=api_remote_port,
        gcs_local_port=None if no_gcs_link else gcs_local_port,
        gcs_remote_host=gcs_remote_host,
        gcs_remote_port=gcs_remote_port,
    )
    try:
        config = ServerConfig(
            namespace=namespace,
            speed=speed_k,
            seed=seed,
            links=tuple(links),
            mocap=mocap,
            zenoh_enabled=not no_zenoh,
            zenoh_listen=tuple(zenoh_listen or ()),
            zenoh_connect=connect,
            zenoh_config=zenoh_config,
            duration_s=duration_s,
            chunk_loops=chunk_steps,
            lockstep=lockstep,
            lockstep_peers=peers,
            lockstep_start_timeout_s=lockstep_start_timeout_s,
            lockstep_peer_timeout_s=lockstep_peer_timeout_s,
            signing_key=None if signing is None else signing.key,
            estimator_ready_s=estimator_ready_s,
        )
    except (BusConfigError, ValueError) as exc:
        _usage_error(str(exc))
        return
    try:
        server = SimServer(config)
    except BusConfigError as exc:
        _usage_error(str(exc))
        return
    except OSError as exc:
        typer.echo(
            f"vehicle-sim: error: cannot open the MAVLink UDP sockets on {bind_host} "
            f"({exc.strerror or exc}); is another simulator or PX4 SITL running? "
            "Choose other ports with --api-local-port / --gcs-local-port.",
            err=True,
        )
        raise typer.Exit(1) from None

    def on_signal(signum, frame) -> None:
        server.request_stop()

    def print_stats(signum=None, frame=None) -> None:
        print(f"vehicle-sim: stats {json.dumps(server.stats(), sort_keys=True)}", flush=True)

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGUSR1, print_stats)
    ports = server.mavlink.local_ports()
    link_text = ", ".join(
        f"{link.name} {link.config.bind_host}:{ports[link.name]} -> "
        f"{link.config.remote_host}:{link.config.remote_port}"
        for link in server.mavlink.links
    )
    zenoh_text = "off" if no_zenoh else (
        f"listen {list(config.zenoh_listen)} connect {list(config.zenoh_connect)}"
    )
    print(
        f"vehicle-sim: ready, namespace {namespace}, speed {'max' if speed_k is None else f'{speed_k:g}'}"
        f"{', lockstep' if lockstep else ''}, MAVLink {link_text}, "
        f"Zenoh {zenoh_text}, signing "
        f"{'off' if signing is None else 'on (key from ' + signing.source + ')'}",
        flush=True,
    )
    failed = None
    try:
        server.run()
    except LockstepStartTimeout as exc:
        failed = exc
    finally:
        server.close()
        print_stats()
    if failed is not None:
        typer.echo(f"vehicle-sim: error: {failed}", err=True)
        raise typer.Exit(1)
    print("vehicle-sim: stopped", flush=True)


def main() -> None:
    """Entry point of the ``vehicle-sim`` console script."""
    try:
        app(standalone_mode=True)
    except KeyboardInterrupt:  # a second Ctrl-C during shutdown
        sys.exit(0)

"""``arms-emulator``: the dual-arm servo emulator as its own process.

With no arguments it listens on tcp/127.0.0.1:7447 (multicast scouting off) under the namespace
``uav1``. Bad arguments give a message naming the option and exit code 2; SIGTERM and SIGINT stop
it cleanly (exit code 0), printing the emulator's counters (``ArmEmulator.stats()``) on a
``stats`` line first. The emulator is always a possible lockstep peer of ``vehicle-sim
--lockstep`` (its liveliness token is declared, a lockstep clock drives it); ``--lockstep`` also
keeps it silent until the simulator's clock starts.
"""

from __future__ import annotations

import json
import signal
import sys
import threading
from typing import Annotated

import typer

from aerial_interfaces.bus import DEFAULT_NAMESPACE, BusConfigError

app = typer.Typer(add_completion=False, help="Dual-arm smart-servo emulator on the Zenoh arm bus.")


def _usage_error(message: str) -> None:
    typer.echo(f"arms-emulator: error: {message}", err=True)
    raise typer.Exit(2)


@app.command()
def emulate(
    zenoh_listen: Annotated[
        list[str] | None,
        typer.Option("--zenoh-listen", metavar="ENDPOINT", help="Zenoh endpoint to listen on (repeatable). Default tcp/127.0.0.1:7447 when no Zenoh option is given."),
    ] = None,
    zenoh_connect: Annotated[
        list[str] | None,
        typer.Option("--zenoh-connect", metavar="ENDPOINT", help="Zenoh endpoint to connect to (repeatable, retried until reachable)."),
    ] = None,
    zenoh_config: Annotated[
        str | None, typer.Option("--zenoh-config", metavar="FILE", help="Zenoh JSON5 configuration file.")
    ] = None,
    namespace: Annotated[str, typer.Option("--namespace", help="Vehicle namespace prefixing every key.")] = DEFAULT_NAMESPACE,
    rate_hz: Annotated[float, typer.Option("--rate-hz", help="Joint-state publication rate [Hz], on the sim clock when one is published.")] = 100.0,
    stuck_joint: Annotated[
        list[str] | None,
        typer.Option("--stuck-joint", metavar="SIDE:INDEX", help="Fault: jam a joint, e.g. right:3 (repeatable)."),
    ] = None,
    stuck_after_s: Annotated[float, typer.Option("--stuck-after-s", help="Fault: the stuck joints jam this long after start-up [s].")] = 0.0,
    drop_fraction: Annotated[float, typer.Option("--drop-fraction", help="Fault: fraction of command and state messages lost (0..1).")] = 0.0,
    added_latency_s: Annotated[float, typer.Option("--added-latency-s", help="Fault: extra delay before a command reaches the servos [s].")] = 0.0,
    latency_s: Annotated[float, typer.Option("--latency-s", help="Servo-bus transport latency of the model [s].")] = 0.002,
    seed: Annotated[int, typer.Option("--seed", help="Seed of the fault generator.")] = 0,
    lockstep: Annotated[
        bool,
        typer.Option("--lockstep", help="Wait for the simulator's clock: no state on the wall clock, so a lockstep run's states are reproducible from its first tick (a lockstep clock is followed with or without this)."),
    ] = False,
) -> None:
    """Emulate the two 4-joint arms: commands in, joint states out, an info queryable."""
    from arms.emulator import ArmEmulator, EmulatorConfig, default_listen, parse_stuck_joint
    from arms.servo import ServoParams

    try:
        stuck = tuple(parse_stuck_joint(s) for s in (stuck_joint or []))
        servo = ServoParams(latency_s=latency_s)
        config = EmulatorConfig(
            namespace=namespace,
            rate_hz=rate_hz,
            servo=servo,
            stuck_joints=stuck,
            stuck_after_s=stuck_after_s,
            drop_fraction=drop_fraction,
            added_latency_s=added_latency_s,
            seed=seed,
            lockstep=lockstep,
        )
    except ValueError as exc:
        _usage_error(str(exc).replace("ServoParams.latency_s", "--latency-s"))
        return

    from aerial_interfaces.bus import build_config

    listen = default_listen(zenoh_listen or [], zenoh_connect or [], zenoh_config)
    try:
        zconfig = build_config(listen=listen, connect=zenoh_connect or [], config_file=zenoh_config)
    except BusConfigError as exc:
        _usage_error(str(exc))
        return

    import zenoh

    try:
        session = zenoh.open(zconfig)
    except Exception as exc:  # zenoh's own error type: e.g. the port is taken
        typer.echo(f"arms-emulator: error: cannot open the Zenoh session on {listen or zenoh_connect}: {exc}", err=True)
        raise typer.Exit(1) from None

    emulator = ArmEmulator(session, config)

    def on_signal(signum: int, frame: object) -> None:
        emulator.stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    typer.echo(
        f"arms-emulator: ready, namespace {namespace!r}, listening on {', '.join(listen) or '-'}, "
        f"connecting to {', '.join(zenoh_connect or []) or '-'}, states at {rate_hz:g} Hz",
    )
    sys.stdout.flush()
    # The loop runs in a thread so the main thread stays free to take signals.
    runner = threading.Thread(target=emulator.run, name="arms-emulator", daemon=True)
    runner.start()
    while runner.is_alive():
        runner.join(0.1)
    emulator.close()
    session.close()
    typer.echo(f"arms-emulator: stats {json.dumps(emulator.stats(), separators=(',', ':'))}")
    typer.echo("arms-emulator: stopped")


def main() -> None:
    app(prog_name="arms-emulator")


if __name__ == "__main__":
    main()

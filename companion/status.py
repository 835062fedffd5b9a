"""``companion status``: connect to a vehicle (and optionally the arm bus) and show its state.

One-shot (default): connect, wait for the vehicle's heartbeat (``--timeout``), listen a little
longer so message rates mean something, print one Rich report and exit (0: vehicle seen, 1: no
vehicle, 2: bad options). ``--watch`` keeps a live view, refreshed every ``--period`` seconds,
until Ctrl-C (or ``--duration``).

Shown: PX4 mode, armed state, system status, landed state; position and velocity
(LOCAL_POSITION_NED), attitude (ATTITUDE); ground truth when the simulator sends it; link health
(state, heartbeat age, message rates, bad frames); the latest STATUSTEXTs; with
``--zenoh-connect``, both arms' joint states and their age (via :class:`companion.arm_client.ArmClient`).

The tool identifies itself as a ground station (system 245, component 190, MAV_TYPE_GCS), so it
can watch a vehicle the companion is flying: point it at a link of its own (e.g. PX4's GCS link,
``udpin://0.0.0.0:14550``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Annotated, Any

import typer
from rich.console import Console, Group
from rich.live import Live
from rich.markup import escape
from rich.panel import Panel
from rich.table import Table

__all__ = ["StatusReport", "collect", "render", "status"]

STATUS_SYSTEM_ID = 245
STATUS_COMPONENT_ID = 190  # MAV_COMP_ID_MISSIONPLANNER
_MAV_TYPE_GCS = 6


@dataclass(frozen=True)
class ArmReport:
    side: str
    seen: bool
    age_s: float | None
    stale: bool
    position_rad: tuple[float, ...]
    velocity_rad_s: tuple[float, ...]
    malformed: int


@dataclass(frozen=True)
class StatusReport:
    """Everything ``companion status`` shows, collected at one instant."""

    url: str
    link_state: str
    vehicle_ids: tuple[int, int] | None
    heartbeat_age_s: float | None
    rates_hz: dict[str, float]
    bad_frames: int
    telemetry: Any  # companion.link.TelemetrySnapshot
    arms: tuple[ArmReport, ...] | None


def collect(link: Any, arm_client: Any | None = None) -> StatusReport:
    """Snapshot a :class:`companion.link.VehicleLink` (and the arms, if an ArmClient is given)."""
    from companion.link import LinkState

    conn = link.connection
    arms = None
    if arm_client is not None:
        reports = []
        for side in ("left", "right"):
            h = arm_client.health(side)
            st = arm_client.latest_state(side)
            reports.append(ArmReport(
                side=side, seen=st is not None, age_s=h.state_age_s, stale=h.stale,
                position_rad=tuple(st.position_rad) if st else (),
                velocity_rad_s=tuple(st.velocity_rad_s) if st else (),
                malformed=arm_client.malformed_count(side),
            ))
        arms = tuple(reports)
    seen = conn.state is not LinkState.CONNECTING
    return StatusReport(
        url=str(conn.url), link_state=conn.state.value, vehicle_ids=conn.vehicle_ids if seen else None,
        heartbeat_age_s=conn.heartbeat_age_s(), rates_hz=conn.message_rates_hz(window_s=1.0),
        bad_frames=conn.stats().bad_frames, telemetry=link.telemetry.snapshot(), arms=arms,
    )


def _fmt_vec(v: Any, fmt: str = "{:+.2f}") -> str:
    return "(" + ", ".join(fmt.format(x) for x in v) + ")" if v is not None else "-"


def render(report: StatusReport) -> Group:
    """The Rich renderable of a report."""
    tm = report.telemetry
    vehicle = Table.grid(padding=(0, 2))
    vehicle.add_column(style="bold")
    vehicle.add_column()
    hb = tm.heartbeat
    if hb is not None:
        vehicle.add_row("mode", f"{hb.mode} (custom_mode 0x{hb.custom_mode:x}, base_mode {hb.base_mode})")
        vehicle.add_row("armed", "[red]ARMED[/red]" if hb.armed else "disarmed")
        vehicle.add_row("system status", hb.system_status_name)
    else:
        vehicle.add_row("mode", "- (no heartbeat)")
    if tm.extended_sys_state is not None:
        vehicle.add_row("landed state", tm.extended_sys_state.landed_state)
    if tm.sys_status is not None:
        vehicle.add_row("preflight checks", "pass" if tm.sys_status.prearm_ok else "[red]failing[/red]")
    lp = tm.local_position
    vehicle.add_row(escape("position NED [m]"), _fmt_vec(lp.position_ned) if lp else "-")
    vehicle.add_row(escape("velocity NED [m/s]"), _fmt_vec(lp.velocity_ned) if lp else "-")
    att = tm.attitude
    if att is not None:
        rpy = (math.degrees(att.roll_rad), math.degrees(att.pitch_rad), math.degrees(att.yaw_rad))
        vehicle.add_row(escape("roll, pitch, yaw [deg]"), _fmt_vec(rpy, "{:+.1f}"))
    gt = tm.ground_truth
    if gt is not None and gt.position_ned is not None:
        vehicle.add_row(escape("ground truth NED [m]"), _fmt_vec(gt.position_ned))

    link = Table.grid(padding=(0, 2))
    link.add_column(style="bold")
    link.add_column()
    state_style = {"connected": "green", "lost": "red", "connecting": "yellow"}[report.link_state]
    link.add_row("url", report.url)
    link.add_row("link", f"[{state_style}]{report.link_state}[/{state_style}]")
    if report.vehicle_ids is not None:
        link.add_row("vehicle", f"system {report.vehicle_ids[0]}, component {report.vehicle_ids[1]}")
    age = report.heartbeat_age_s
    link.add_row("heartbeat age", f"{age:.2f} s" if age is not None else "-")
    link.add_row("bad frames", str(report.bad_frames))
    rates = Table("message", escape("rate [Hz]"), box=None, pad_edge=False)
    for name, hz in sorted(report.rates_hz.items()):
        rates.add_row(name, f"{hz:.1f}")

    parts: list[Any] = [
        Panel(vehicle, title="vehicle", expand=False),
        Panel(Group(link, rates), title="link", expand=False),
    ]
    if tm.statustexts:
        texts = Table.grid(padding=(0, 1))
        for st in tm.statustexts[-5:]:
            texts.add_row(escape(f"[{st.severity_name}]"), escape(st.text))
        parts.append(Panel(texts, title="status texts", expand=False))
    if report.arms is not None:
        arms = Table("arm", "state", escape("age [s]"), escape("joints [deg]"), "malformed", box=None)
        for a in report.arms:
            if not a.seen:
                arms.add_row(a.side, "[yellow]no state[/yellow]", "-", "-", str(a.malformed))
                continue
            joints = _fmt_vec([math.degrees(q) for q in a.position_rad], "{:+.1f}")
            state = "[red]stale[/red]" if a.stale else "[green]ok[/green]"
            arms.add_row(a.side, state, f"{a.age_s:.3f}" if a.age_s is not None else "-", joints,
                         str(a.malformed))
        parts.append(Panel(arms, title="arms", expand=False))
    return Group(*parts)


def status(
    mavlink_url: Annotated[str, typer.Option("--mavlink", metavar="URL", help="MAVLink URL, e.g. udpin://0.0.0.0:14550 (see companion.link.url).")],
    zenoh_connect: Annotated[
        list[str] | None,
        typer.Option("--zenoh-connect", metavar="ENDPOINT", help="Zenoh endpoint of the arm bus (repeatable); shows the arm states."),
    ] = None,
    namespace: Annotated[str, typer.Option("--namespace", help="Vehicle namespace of the Zenoh keys.")] = "uav1",
    timeout_s: Annotated[float, typer.Option("--timeout", help="Seconds to wait for the vehicle's heartbeat.")] = 5.0,
    watch: Annotated[bool, typer.Option("--watch", help="Live view until Ctrl-C.")] = False,
    period_s: Annotated[float, typer.Option("--period", help="Refresh period of --watch [s].")] = 0.5,
    duration_s: Annotated[float | None, typer.Option("--duration", help="With --watch: stop after this many seconds.")] = None,
    signing_key_file: Annotated[
        str | None,
        typer.Option("--signing-key-file", metavar="FILE", help="MAVLink 2 signing key: a file holding 64 hex characters (32 bytes). Default: $MAVLINK_SIGNING_KEY if set, else signing off."),
    ] = None,
) -> None:
    """Connect and show mode, armed state, position, link health and arm states."""
    from aerial_interfaces.signing_key import SigningKeyError, load_signing_key
    from companion.link import LinkError, LinkUrlError, SigningConfig, VehicleLink, parse_link_url

    console = Console()
    err = Console(stderr=True, soft_wrap=True)
    try:
        url = parse_link_url(mavlink_url)
    except LinkUrlError as exc:
        err.print(f"companion status: error: --mavlink: {exc}", markup=False, highlight=False)
        raise typer.Exit(2) from None
    checked = [("--timeout", timeout_s), ("--period", period_s)]
    if duration_s is not None:
        checked.append(("--duration", duration_s))
    for name, value in checked:
        if not (math.isfinite(value) and value > 0):
            err.print(f"companion status: error: {name} must be a positive number of seconds, got {value}")
            raise typer.Exit(2)
    from aerial_interfaces.bus import (
        BusConfigError,
        open_session,
        validate_endpoint,
        validate_namespace,
    )

    try:  # checked up front, with or without --zenoh-connect (issue 7: bad options exit 2 at once)
        validate_namespace(namespace)
        for endpoint in zenoh_connect or []:
            validate_endpoint(endpoint, "--zenoh-connect")
    except BusConfigError as exc:
        err.print(f"companion status: error: {exc}", markup=False, highlight=False)
        raise typer.Exit(2) from None

    try:
        loaded_key = load_signing_key(signing_key_file)
    except SigningKeyError as exc:
        err.print(f"companion status: error: {exc}", markup=False, highlight=False)
        raise typer.Exit(2) from None
    signing = None if loaded_key is None else SigningConfig(secret_key=loaded_key.key)

    session = arm_client = None
    link = VehicleLink(url, system_id=STATUS_SYSTEM_ID, component_id=STATUS_COMPONENT_ID,
                       signing=signing)
    link.connection.mav_type = _MAV_TYPE_GCS
    try:
        if zenoh_connect:
            try:
                validate_namespace(namespace)
                session = open_session(connect=zenoh_connect)
            except BusConfigError as exc:
                err.print(f"companion status: error: {exc}", markup=False, highlight=False)
                raise typer.Exit(2) from None
            from companion.arm_client import ArmClient

            arm_client = ArmClient(session, namespace)
        try:
            link.start()
        except LinkError as exc:
            err.print(f"companion status: error: {exc}", markup=False, highlight=False)
            raise typer.Exit(1) from None
        t0 = time.monotonic()
        try:
            link.wait_vehicle(timeout_s)
        except LinkError as exc:
            err.print(f"companion status: {exc}", markup=False, highlight=False)
            raise typer.Exit(1) from None
        if not watch:
            # listen one second more so rates are measured, and the arms can answer
            time.sleep(max(0.0, min(1.0 - (time.monotonic() - t0), 1.0)) + 0.2)
            console.print(render(collect(link, arm_client)))
            return
        end = None if duration_s is None else time.monotonic() + duration_s
        try:
            with Live(render(collect(link, arm_client)), console=console, refresh_per_second=4) as live:
                while end is None or time.monotonic() < end:
                    time.sleep(period_s)
                    live.update(render(collect(link, arm_client)))
        except KeyboardInterrupt:
            pass
    finally:
        link.close()
        if arm_client is not None:
            arm_client.close()
        if session is not None:
            session.close()

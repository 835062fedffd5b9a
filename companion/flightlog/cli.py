"""`companion log info|plot|export`: inspect a flight log. A damaged log gets a clear message on
stderr and whatever could be recovered; exit codes: 0 done, 1 the file is not a readable log,
2 bad options."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

from companion.flightlog.reader import FlightLog, LogReadError, read_log

app = typer.Typer(no_args_is_help=True, add_completion=False, help="Inspect flight logs (MCAP).")


def _fail(file: Path, what: str, e: Exception) -> typer.Exit:
    """Last resort for a log whose messages decode but do not have the documented shape."""
    typer.echo(f"error: {file}: cannot {what}: {type(e).__name__}: {e} (see docs/log-format.md)", err=True)
    return typer.Exit(1)


def _open(file: Path) -> FlightLog:
    try:
        log = read_log(file)
    except LogReadError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(1) from None
    if not log.recovery.clean:
        typer.echo(f"warning: {file}: {log.recovery.describe()}", err=True)
        typer.echo("warning: what follows is what could be recovered", err=True)
    return log


@app.command("info")
def info(
    file: Annotated[Path, typer.Argument(help="flight log (.mcap)")],
    as_json: Annotated[bool, typer.Option("--json", help="print the numbers as JSON")] = False,
) -> None:
    """Duration, topics (counts, rates, gaps), mission and phases, tasks (activations, time
    active, errors, safety margins), failsafes, and whether the log was cut short."""
    from companion.flightlog.info import format_info, log_info

    log = _open(file)
    try:
        li = log_info(log)
        text = json.dumps(li.to_dict(), indent=2) if as_json else format_info(li)
    except Exception as e:  # noqa: BLE001 - a message of the wrong shape must not give a traceback
        raise _fail(file, "summarise the log", e) from None
    typer.echo(text)


@app.command("plot")
def plot(
    file: Annotated[Path, typer.Argument(help="flight log (.mcap)")],
    out: Annotated[Path, typer.Option("--out", "-o", help="directory for the PNG figures")] = Path("plots"),
) -> None:
    """PNG figures in the manner of the paper's Fig. 3, 4, 7 and 10."""
    from companion.flightlog.plot import plot_all

    log = _open(file)
    try:
        paths = plot_all(log, out)
    except OSError as e:
        typer.echo(f"error: cannot write the figures in {out}: {e.strerror or e}", err=True)
        raise typer.Exit(1) from None
    except Exception as e:  # noqa: BLE001 - a message of the wrong shape must not give a traceback
        raise _fail(file, "plot the log", e) from None
    if not paths:
        typer.echo(f"{file}: no /tasks data to plot", err=True)
        return
    for p in paths:
        typer.echo(f"wrote {p}")


#: The notice of ``log export --csv`` (the option's old name; ``plot`` has always said --out).
CSV_DEPRECATED = "warning: `companion log export --csv DIR` is deprecated, use --out DIR"


@app.command("export")
def export(
    ctx: typer.Context,
    file: Annotated[Path, typer.Argument(help="flight log (.mcap)")],
    out: Annotated[Path | None, typer.Option("--out", "-o", help="directory for the CSV files (required)")] = None,
    topics: Annotated[list[str] | None, typer.Option("--topics", "-t", help="topics to export (repeat or comma-separate)")] = None,
    start: Annotated[float | None, typer.Option("--start", help="keep messages from this log time (s)")] = None,
    end: Annotated[float | None, typer.Option("--end", help="keep messages up to this log time (s)")] = None,
    csv: Annotated[Path | None, typer.Option("--csv", hidden=True, help="deprecated: --out")] = None,
) -> None:
    """One CSV per topic, nested fields flattened (like pyulog's ulog2csv)."""
    from companion.flightlog.export import ExportError, export_csv

    if csv is not None:
        typer.echo(CSV_DEPRECATED, err=True)
        if out is not None and out != csv:
            ctx.fail(f"--csv {csv} and --out {out} name two directories; give --out only")
        out = csv
    if out is None:
        ctx.fail("Missing option '--out' (the directory for the CSV files).")
    log = _open(file)
    names = [t for item in topics or [] for t in item.split(",") if t.strip()]
    try:
        paths = export_csv(log, out, topics=names or None, start_s=start, end_s=end)
    except ExportError as e:
        typer.echo(f"error: {e}", err=True)
        raise typer.Exit(2) from None
    except OSError as e:
        typer.echo(f"error: cannot write the CSV files in {out}: {e.strerror or e}", err=True)
        raise typer.Exit(1) from None
    for p in paths:
        typer.echo(f"wrote {p}")

"""`companion mission check|preview|schema`: validate a mission without flying, run its IK on the
kinematic model, print its JSON Schema.

The mission modules are imported inside the commands, so `companion --help` and the other
commands do not pay for pydantic and the IK package at start-up."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated

import typer

app = typer.Typer(no_args_is_help=True, add_completion=False, help="Validate missions and export their schema.")


def mission_json_schema() -> dict:
    """The JSON Schema of a mission file (draft 2020-12), for editors and yaml-language-server."""
    from companion.missions.schema import Mission

    schema = Mission.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    schema["title"] = "companion mission"
    schema["patternProperties"] = {"^x-": {"description": "extension keys, e.g. for YAML anchors; ignored"}}
    return schema


@app.command("check")
def check(
    file: Annotated[Path, typer.Argument(help="mission YAML file")],
    urdf: Annotated[
        Path | None, typer.Option(help="robot model to validate joint names against (default: the platform's)")
    ] = None,
) -> None:
    """Validate FILE without flying: exit 0 and print a summary when valid, exit 2 and list every
    error (file:line: field: what is allowed) when not."""
    from companion.missions.issues import MissionError
    from companion.missions.loader import load_mission
    from companion.missions.summary import summarize

    try:
        mission = load_mission(file, urdf_path=urdf)
    except MissionError as e:
        for issue in e.issues:
            typer.echo(str(issue), err=True)
        n = len(e.issues)
        typer.echo(f"{file}: {n} error{'s' if n != 1 else ''}; the mission is not valid", err=True)
        raise typer.Exit(2) from None
    for line in summarize(mission):
        typer.echo(line)
    typer.echo(f"{file}: valid")


@app.command("preview")
def preview(
    file: Annotated[Path, typer.Argument(help="mission YAML file")],
) -> None:
    """Run FILE's execute and hold phases through its IK on the kinematic model (the IK's own
    state integrated exactly: no vehicle, servos or estimator) and print which set-based tasks
    activate, for how long, and the task errors. Seconds, not a flight: for trying paths, targets
    and initial joints. An aerial mission with `ik.vehicle_pose: reference` flies this same IK."""
    from companion.control.preview import preview_mission
    from companion.missions.issues import MissionError
    from companion.missions.loader import load_mission

    try:
        mission = load_mission(file)
    except MissionError as e:
        for issue in e.issues:
            typer.echo(str(issue), err=True)
        raise typer.Exit(2) from None
    for line in preview_mission(mission).lines():
        typer.echo(line)


@app.command("schema")
def schema(
    out: Annotated[Path | None, typer.Option("--out", "-o", help="write to this file instead of stdout")] = None,
) -> None:
    """Print the JSON Schema of mission files. In a mission, the first line
    `# yaml-language-server: $schema=mission.schema.json` lets editors complete and check it."""
    text = json.dumps(mission_json_schema(), indent=2) + "\n"
    if out is None:
        typer.echo(text, nl=False)
    else:
        out.write_text(text, encoding="utf-8")
        typer.echo(f"wrote {out}")

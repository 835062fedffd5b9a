"""One spelling for an output path on every command line (issue 12, item 8).

Every option of ``companion``, ``vehicle-sim`` and ``arms-emulator`` whose value is a path (a
``Path``, or a metavar FILE, DIR or PATH) is classified below as an input or an output; a new path option fails the test until it is. An
output is ``--out`` / ``-o`` (``companion mission schema``, ``companion log plot``, ``companion log
export``), except the flight log that ``companion sim`` and ``companion run`` record, which is
``--log`` (the file the ``companion log`` commands read). An old spelling survives only as a hidden
option whose help says ``deprecated: <the new one>`` and that prints one line on stderr when used
(``log export --csv``, tested in tests/companion/test_log_cli.py). No option, hidden or not, is
spelled ``--output``, ``--dir``, ``--outdir`` and the like.
"""

from __future__ import annotations

import typing
from pathlib import Path
from typing import Any

import pytest
import typer

from arms.cli import app as arms_app
from companion.cli import app as companion_app
from vehicle_sim.cli import app as sim_app

PROGRAMS = {"companion": companion_app, "vehicle-sim": sim_app, "arms-emulator": arms_app}

INPUT, OUTPUT, FLIGHT_LOG, DEPRECATED = "input", "output", "flight log", "deprecated alias"

#: (program and subcommand, option) -> what its path is.
PATH_OPTIONS: dict[tuple[str, str], str] = {
    ("companion mission check", "--urdf"): INPUT,
    ("companion mission schema", "--out"): OUTPUT,
    ("companion log plot", "--out"): OUTPUT,
    ("companion log export", "--out"): OUTPUT,
    ("companion log export", "--csv"): DEPRECATED,
    ("companion sim", "--log"): FLIGHT_LOG,
    ("companion sim", "--signing-key-file"): INPUT,
    ("companion run", "--log"): FLIGHT_LOG,
    ("companion run", "--zenoh-config"): INPUT,
    ("companion run", "--signing-key-file"): INPUT,
    ("companion status", "--signing-key-file"): INPUT,
    ("vehicle-sim", "--zenoh-config"): INPUT,
    ("vehicle-sim", "--signing-key-file"): INPUT,
    ("arms-emulator", "--zenoh-config"): INPUT,
}

#: Spellings of an output path that are not ``--out``.
OTHER_OUTPUT_SPELLINGS = {"--output", "--output-dir", "--out-dir", "--outdir", "--dir", "--dest", "--destination",
                          "--csv-dir", "--plot-dir", "--output-file", "--out-file"}


def _options(command: Any, prefix: str) -> list[tuple[str, Any]]:
    """(program and subcommand, option) of every option of ``command`` and its subcommands."""
    if hasattr(command, "commands"):
        return [o for name, sub in command.commands.items() for o in _options(sub, f"{prefix} {name}")]
    return [(prefix, p) for p in command.params if p.param_type_name == "option"]


def _all_options() -> list[tuple[str, Any]]:
    return [o for name, app in PROGRAMS.items() for o in _options(typer.main.get_command(app), name)]


def _is_path(option: Any) -> bool:
    """A ``Path`` option, or a ``str`` one whose metavar says it is a path (FILE, DIR, PATH)."""
    tp = option.type_descriptor.annotation
    args = typing.get_args(tp)
    if tp is Path or Path in args or any(Path in typing.get_args(a) for a in args):
        return True
    return any(word in (option.metavar or "").upper() for word in ("FILE", "DIR", "PATH"))


def test_every_path_option_is_classified() -> None:
    found = {(where, p.opts[0]) for where, p in _all_options() if _is_path(p)}
    assert found == set(PATH_OPTIONS), (
        f"unclassified: {sorted(found - set(PATH_OPTIONS))}; gone: {sorted(set(PATH_OPTIONS) - found)}")


@pytest.mark.parametrize("where, name", [k for k, v in PATH_OPTIONS.items() if v == OUTPUT])
def test_outputs_are_out_with_short_o(where: str, name: str) -> None:
    (option,) = [p for w, p in _all_options() if w == where and p.opts[0] == name]
    assert option.opts == ["--out", "-o"] and not option.hidden


def test_the_flight_log_of_sim_and_run_is_log() -> None:
    logs = {(w, p.opts[0]) for w, p in _all_options() if _is_path(p) and PATH_OPTIONS.get((w, p.opts[0])) == FLIGHT_LOG}
    assert logs == {("companion sim", "--log"), ("companion run", "--log")}


def test_no_option_spells_an_output_otherwise() -> None:
    bad = [(w, o) for w, p in _all_options() for o in (*p.opts, *p.secondary_opts) if o in OTHER_OUTPUT_SPELLINGS]
    assert bad == []


def test_hidden_options_are_deprecated_aliases_of_a_visible_one() -> None:
    options = _all_options()
    hidden = [(w, p) for w, p in options if p.hidden]
    assert {(w, p.opts[0]) for w, p in hidden} == {k for k, v in PATH_OPTIONS.items() if v == DEPRECATED}
    for where, p in hidden:
        assert p.help.startswith("deprecated: "), (where, p.opts)
        new = p.help.removeprefix("deprecated: ").split()[0]
        assert any(w == where and new in q.opts and not q.hidden for w, q in options), (where, p.opts, new)

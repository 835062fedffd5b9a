"""Error translation: pydantic's validation errors as :class:`MissionIssue` s with file:line,
the field path as written in the file, and the allowed keys, types and values.

    try:
        S.Mission.model_validate(data)
    except ValidationError as e:
        issues = structure_issues(e, data, lines, "x.yaml")

pydantic locates an error by a path through the *model* (which includes the tag of a
discriminated union, e.g. ``('tasks', 3, 'joint_limit', 'thresholds')``); the file's line needs
the path through the *data* (``tasks[3].thresholds``), and an unknown key or type needs the keys
or tags of the model at that place, which this module finds by walking the schema's types.
"""

from __future__ import annotations

import types
import typing
from typing import Any

from pydantic import BaseModel, ValidationError

from companion.missions import schema as S
from companion.missions.issues import MissionIssue
from companion.missions.yaml_lines import DataPath, fmt_path, line_of

__all__ = ["structure_issues", "translate_error"]


def _unwrap(tp: Any) -> Any:
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _tags(tp: Any) -> list[str]:
    if typing.get_origin(tp) is typing.Annotated:
        return [m.tag for m in typing.get_args(tp)[1:] if hasattr(m, "tag")]
    return []


def _step(tp: Any, elem: Any) -> Any:
    """The type reached from ``tp`` by one element of a pydantic error location."""
    tp = _unwrap(tp)
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        members = [m for m in typing.get_args(tp) if m is not type(None)]
        for m in members:
            base = _unwrap(m)
            if elem in _tags(m):
                return m
            if isinstance(base, type) and issubclass(base, BaseModel) and "type" in base.model_fields:
                lit = typing.get_args(base.model_fields["type"].annotation)
                if elem in lit:
                    return base
        # An Optional[...] steps into its only member.
        if len(members) == 1:
            return _step(members[0], elem)
        return tp
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        if isinstance(elem, str) and elem in tp.model_fields:
            return tp.model_fields[elem].annotation
        return tp
    if origin in (list, tuple) and isinstance(elem, int):
        return typing.get_args(tp)[0]
    if origin is dict:
        return typing.get_args(tp)[1]
    return tp


def _model_fields_at(loc: tuple[Any, ...]) -> list[str] | None:
    tp: Any = S.Mission
    for e in loc:
        tp = _step(tp, e)
    base = _unwrap(tp)
    if typing.get_origin(base) in (typing.Union, types.UnionType):
        ms = [_unwrap(m) for m in typing.get_args(base) if m is not type(None)]
        if len(ms) == 1:
            base = ms[0]
    if isinstance(base, type) and issubclass(base, BaseModel):
        return list(base.model_fields)
    return None


def _union_tags_at(loc: tuple[Any, ...]) -> list[str]:
    tp: Any = S.Mission
    for e in loc:
        tp = _step(tp, e)
    base = _unwrap(tp)
    out: list[str] = []
    for m in typing.get_args(base):
        mm = _unwrap(m)
        if isinstance(mm, type) and issubclass(mm, BaseModel) and "type" in mm.model_fields:
            out.extend(typing.get_args(mm.model_fields["type"].annotation))
    return out


def _data_path(data: Any, loc: tuple[Any, ...], missing: bool) -> DataPath:
    """Turn a pydantic location (which includes union tags) into a path in the data."""
    path: list[str | int] = []
    cur = data
    for i, e in enumerate(loc):
        if isinstance(cur, dict) and e in cur:
            path.append(e)
            cur = cur[e]
        elif isinstance(cur, list) and isinstance(e, int) and 0 <= e < len(cur):
            path.append(e)
            cur = cur[e]
        elif missing and i == len(loc) - 1 and isinstance(cur, dict):
            path.append(e)
        # else: a union tag, which has no counterpart in the data
    return tuple(path)


def _short(v: Any) -> str:
    s = repr(v)
    return s if len(s) <= 60 else s[:57] + "..."


def translate_error(err: dict[str, Any], data: Any) -> tuple[DataPath, str]:
    """One pydantic error (an item of ``ValidationError.errors()``) as the path in ``data`` it is
    about and a message that says what is allowed (the keys, the union tags) and what was given."""
    kind = err["type"]
    loc = tuple(err["loc"])
    path = _data_path(data, loc, missing=(kind == "missing"))
    ctx = err.get("ctx") or {}
    if kind == "missing":
        return path, "required field is missing"
    if kind == "extra_forbidden":
        allowed = _model_fields_at(loc[:-1]) or []
        return path, f"unknown key {str(loc[-1])!r}; allowed keys: {', '.join(allowed)}"
    if kind == "union_tag_invalid":
        exp = ctx.get("expected_tags", "")
        return path + ("type",), f"unknown type {ctx.get('tag')!r}; allowed: {exp}"
    if kind == "union_tag_not_found":
        tags = _union_tags_at(loc)
        return path + ("type",), "required field is missing; allowed: " + ", ".join(
            repr(t) for t in tags
        )
    msg = str(err.get("msg", "invalid"))
    msg = msg.removeprefix("Value error, ")
    if msg.startswith("Input should be"):
        msg = "must be" + msg[len("Input should be") :]
    return path, f"{msg}, got {_short(err.get('input'))}"


def structure_issues(error: ValidationError, data: Any, lines: dict[DataPath, int], file: str) -> list[MissionIssue]:
    """Every error of ``error`` (from validating ``data`` against :class:`~companion.missions.schema.Mission`)
    as an issue at its line of ``file``, sorted by line."""
    issues = []
    for err in error.errors():
        path, msg = translate_error(dict(err), data)
        issues.append(MissionIssue(file, line_of(lines, path), fmt_path(path), msg))
    issues.sort(key=lambda i: i.line)
    return issues

"""`companion log export --out DIR`: one CSV per topic, nested fields flattened (as pyulog's
ulog2csv does for ULog files).

Columns: ``log_time_s`` (the MCAP log time, s), ``sequence``, then every field flattened with dots
for objects and ``[i]`` for list items; a list of objects that carry a ``name`` (the tasks of
``/tasks``) is flattened by name: ``tasks.left_ee.error[0]``. Booleans are written 1/0, missing
fields empty. Files are named ``<log stem>_<topic with / as _>.csv``.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from companion.errors import CompanionError
from companion.flightlog.reader import FlightLog

__all__ = ["flatten", "export_csv", "ExportError"]


class ExportError(CompanionError, ValueError):
    """Bad export options (unknown topics, empty window); the message lists what is allowed."""


def flatten(obj: Any, prefix: str = "") -> dict[str, Any]:
    """Flatten nested dicts and lists into ``{"a.b[0]": value}``."""
    out: dict[str, Any] = {}
    if isinstance(obj, dict):
        for k, v in obj.items():
            out.update(flatten(v, f"{prefix}.{k}" if prefix else str(k)))
    elif isinstance(obj, list):
        named = obj and all(isinstance(x, dict) and isinstance(x.get("name"), str) for x in obj)
        for i, v in enumerate(obj):
            if named:
                rest = {k: x for k, x in v.items() if k != "name"}
                out.update(flatten(rest, f"{prefix}.{v['name']}" if prefix else v["name"]))
            else:
                out.update(flatten(v, f"{prefix}[{i}]"))
    elif isinstance(obj, bool):
        out[prefix] = int(obj)
    else:
        out[prefix] = obj
    return out


def _file_name(stem: str, topic: str) -> str:
    return f"{stem}_{topic.strip('/').replace('/', '_') or 'root'}.csv"


def export_csv(
    log: FlightLog,
    out_dir: str | Path,
    *,
    topics: Sequence[str] | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
    include_text: bool = False,
) -> list[Path]:
    """Write one CSV per topic of ``log`` in ``out_dir``; the paths written.

    ``topics`` restricts the topics (names with or without the leading slash); ``start_s`` and
    ``end_s`` keep the messages with start_s <= log time <= end_s. The mission text of
    ``/mission`` is left out unless ``include_text``.
    """
    available = sorted(log.topics)
    chosen = available
    if topics:
        norm = ["/" + t.lstrip("/") for t in topics]
        unknown = [t for t in norm if t not in log.topics]
        if unknown:
            raise ExportError(
                f"unknown topic(s) {', '.join(unknown)}; topics in this log: {', '.join(available) or 'none'}"
            )
        chosen = norm
    for option, value in (("--start", start_s), ("--end", end_s)):
        if value is not None and not math.isfinite(value):
            raise ExportError(f"{option} must be a finite log time in seconds, got {value}")
    if start_s is not None and end_s is not None and end_s < start_s:
        raise ExportError(f"--end ({end_s}) must not be before --start ({start_s})")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = Path(log.path).stem
    written: list[Path] = []
    for topic in chosen:
        td = log.topics[topic]
        rows: list[dict[str, Any]] = []
        columns: dict[str, None] = {"log_time_s": None, "sequence": None}
        for lt, seq, msg in zip(td.log_time_ns, td.sequence, td.messages, strict=True):
            t = lt / 1e9
            if (start_s is not None and t < start_s) or (end_s is not None and t > end_s):
                continue
            m = msg if include_text or topic != "/mission" else {k: v for k, v in msg.items() if k != "text"}
            row = {"log_time_s": f"{t:.9f}", "sequence": seq} | flatten(m)
            for k in row:
                columns.setdefault(k, None)
            rows.append(row)
        path = out / _file_name(stem, topic)
        with open(path, "w", newline="", encoding="utf-8") as f:
            w = csv.DictWriter(f, fieldnames=list(columns), restval="")
            w.writeheader()
            for r in rows:
                w.writerow({k: (repr(v) if isinstance(v, float) else v) for k, v in r.items()})
        written.append(path)
    return written

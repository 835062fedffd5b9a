"""Read a flight log, recovering what it can from files cut short or corrupted.

    log = read_log("run.mcap")          # LogReadError only when nothing of it is an MCAP log
    log.recovery.clean                  # False if anything was lost; .describe() says what
    log.topic("/tasks").messages        # decoded JSON dicts, in log-time order

First the mcap library's reader (with CRC checks) reads the file. If it fails (no footer, a bad
CRC, a broken record), a fallback scans the records from the start, decodes every chunk whose CRC
holds, skips the ones that do not, resynchronises on the next valid chunk after damaged bytes,
and reports what was lost: the byte ranges, the log-time spans of the lost chunks (from their
headers when readable) and where the file was cut.
"""

from __future__ import annotations

import io
import json
import struct
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from mcap.data_stream import ReadDataStream
from mcap.records import Channel, Chunk, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk

from companion.errors import CompanionError
from companion.flightlog.schemas import TOPICS
from companion.flightlog.writer import SAME_CHANNEL_ORDER

__all__ = ["read_log", "FlightLog", "TopicData", "Recovery", "LostSpan", "LogReadError"]

MAGIC = b"\x89MCAP0\r\n"
_OP_HEADER, _OP_FOOTER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_CHUNK = 1, 2, 3, 4, 5, 6
_OP_METADATA, _OP_DATA_END = 0x0C, 0x0F
_KNOWN_OPS = set(range(1, 0x10))


class LogReadError(CompanionError, ValueError):
    """The file is not a readable flight log at all; the message says why."""


@dataclass
class TopicData:
    """The messages of one topic, in log-time order."""

    topic: str
    schema_name: str
    log_time_ns: list[int] = field(default_factory=list)
    sequence: list[int] = field(default_factory=list)
    messages: list[dict[str, Any]] = field(default_factory=list)

    @property
    def times_s(self) -> np.ndarray:
        return np.asarray(self.log_time_ns, dtype=np.int64) / 1e9

    def __len__(self) -> int:
        return len(self.messages)


@dataclass
class LostSpan:
    """Bytes that could not be used, and the log times they held when known (s)."""

    start_byte: int
    end_byte: int
    reason: str
    t_start_s: float | None = None
    t_end_s: float | None = None

    def describe(self) -> str:
        span = ""
        if self.t_start_s is not None and self.t_end_s is not None:
            span = f", messages from t = {self.t_start_s:.3f} s to {self.t_end_s:.3f} s lost"
        return f"bytes {self.start_byte}-{self.end_byte}: {self.reason}{span}"


@dataclass
class Recovery:
    """What reading the file took: clean, or what was recovered and what was lost."""

    file_size: int
    clean: bool = True
    truncated: bool = False
    reader: str = "mcap"
    chunks_ok: int = 0
    lost: list[LostSpan] = field(default_factory=list)
    undecodable_messages: int = 0
    notes: list[str] = field(default_factory=list)
    summary_recovered: bool = False

    def describe(self) -> str:
        """One paragraph for users: what was recovered and what was lost."""
        if self.clean:
            return "log read cleanly"
        if self.reader == "mcap":
            parts = ["the file reads, but not every message was usable"]
        else:
            parts = [
                f"log damaged: recovered {self.chunks_ok} chunk(s) from the {self.file_size}-byte file by scanning"
            ]
        if self.truncated and self.summary_recovered:
            parts.append("the file ends without its footer and index, but the run's /summary was recovered")
        elif self.truncated:
            parts.append("the file was cut short (no footer, no /summary): the end of the run is missing")
        parts += [s.describe() for s in self.lost]
        if self.undecodable_messages:
            parts.append(
                f"{self.undecodable_messages} message(s) were not JSON objects (or had no known channel) "
                "and were dropped"
            )
        parts += self.notes
        return "; ".join(parts)


@dataclass
class FlightLog:
    """A flight log read from a file."""

    path: Path
    library: str
    topics: dict[str, TopicData]
    metadata: dict[str, dict[str, str]]
    recovery: Recovery

    def topic(self, name: str) -> TopicData:
        """The topic's data (empty when the log has none)."""
        if name in self.topics:
            return self.topics[name]
        schema = TOPICS[name].schema_name if name in TOPICS else ""
        return TopicData(name, schema)

    @property
    def mission(self) -> dict[str, Any] | None:
        m = self.topic("/mission").messages
        return m[0] if m else None

    @property
    def summary(self) -> dict[str, Any] | None:
        m = self.topic("/summary").messages
        return m[-1] if m else None

    @property
    def complete(self) -> bool:
        """True when the run ended cleanly (a /summary was written)."""
        return self.summary is not None

    def time_range_s(self) -> tuple[float, float] | None:
        ts = [t for d in self.topics.values() for t in (d.log_time_ns[:1] + d.log_time_ns[-1:])]
        if not ts:
            return None
        return min(ts) / 1e9, max(ts) / 1e9


# --------------------------------------------------------------------------- collecting
class _Collector:
    def __init__(self) -> None:
        self.schemas: dict[int, str] = {}
        self.channels: dict[int, tuple[str, int]] = {}
        self.raw: list[tuple[int, int, int, bytes]] = []  # channel, log_time, seq, data
        self.metadata: dict[str, dict[str, str]] = {}
        self.library = ""

    def add(self, rec: Any) -> None:
        if isinstance(rec, Header):
            self.library = rec.library
        elif isinstance(rec, Schema):
            self.schemas[rec.id] = rec.name
        elif isinstance(rec, Channel):
            self.channels[rec.id] = (rec.topic, rec.schema_id)
        elif isinstance(rec, Message):
            self.raw.append((rec.channel_id, rec.log_time, rec.sequence, bytes(rec.data)))
        elif isinstance(rec, Metadata):
            self.metadata[rec.name] = dict(rec.metadata)

    def build(self, path: Path, recovery: Recovery) -> FlightLog:
        fallback_names = list(TOPICS)  # the writer registers its channels in this order, ids from 1
        topics: dict[str, TopicData] = {}
        unknown_channels: set[int] = set()
        for ch, lt, seq, data in self.raw:
            if ch in self.channels:
                topic, sid = self.channels[ch]
                schema = self.schemas.get(sid, TOPICS[topic].schema_name if topic in TOPICS else "")
            elif (self.library in ("", *SAME_CHANNEL_ORDER)) and 1 <= ch <= len(fallback_names):
                topic = fallback_names[ch - 1]
                schema = TOPICS[topic].schema_name
                unknown_channels.add(ch)
            else:
                recovery.undecodable_messages += 1
                continue
            try:
                msg = json.loads(data)
            except (ValueError, UnicodeDecodeError):
                recovery.undecodable_messages += 1
                continue
            if not isinstance(msg, dict):
                recovery.undecodable_messages += 1
                continue
            td = topics.setdefault(topic, TopicData(topic, schema))
            td.log_time_ns.append(lt)
            td.sequence.append(seq)
            td.messages.append(msg)
        if unknown_channels:
            recovery.clean = False
            recovery.notes.append(
                "channel records were lost; channels " + ", ".join(str(c) for c in sorted(unknown_channels))
                + " were named from the writer's fixed topic order"
            )
        for td in topics.values():
            order = np.argsort(np.asarray(td.log_time_ns, dtype=np.int64), kind="stable")
            if np.any(order != np.arange(len(order))):
                td.log_time_ns = [td.log_time_ns[i] for i in order]
                td.sequence = [td.sequence[i] for i in order]
                td.messages = [td.messages[i] for i in order]
        if recovery.undecodable_messages:
            recovery.clean = False
        recovery.summary_recovered = "/summary" in topics
        return FlightLog(path, self.library, topics, self.metadata, recovery)


# --------------------------------------------------------------------------- clean path
def _read_clean(path: Path, size: int) -> FlightLog:
    from mcap.reader import make_reader

    col = _Collector()
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True)
        header = reader.get_header()
        col.library = header.library
        summary = reader.get_summary()
        if summary is None:
            raise LogReadError("no summary section")
        for sid, s in summary.schemas.items():
            col.schemas[sid] = s.name
        for cid, c in summary.channels.items():
            col.channels[cid] = (c.topic, c.schema_id)
        for _schema, _channel, message in reader.iter_messages(log_time_order=False):
            col.raw.append((message.channel_id, message.log_time, message.sequence, bytes(message.data)))
        for m in reader.iter_metadata():
            col.metadata[m.name] = dict(m.metadata)
        stats = summary.statistics
        if stats is not None and stats.message_count != len(col.raw):
            raise LogReadError(f"{len(col.raw)} messages read, the statistics say {stats.message_count}")
    return col.build(path, Recovery(size))


# --------------------------------------------------------------------------- fallback scan
def _parse_chunk(body: bytes) -> Chunk:
    return Chunk.read(ReadDataStream(io.BytesIO(body)))


def _chunk_times(body: bytes) -> tuple[float, float] | None:
    if len(body) < 16:
        return None
    t0, t1 = struct.unpack_from("<QQ", body, 0)
    if t1 < t0 or t1 > 10**18:
        return None
    return t0 / 1e9, t1 / 1e9


def _plausible_chunk_at(data: bytes, pos: int) -> bool:
    """Cheap test that a chunk record starts at ``pos`` (opcode, length, compression name)."""
    if pos + 9 + 36 > len(data) or data[pos] != _OP_CHUNK:
        return False
    length = int.from_bytes(data[pos + 1 : pos + 9], "little")
    if length < 36 or pos + 9 + length > len(data):
        return False
    b = pos + 9
    n = int.from_bytes(data[b + 28 : b + 32], "little")
    if n not in (0, 3, 4):
        return False
    comp = data[b + 32 : b + 32 + n]
    return comp in (b"", b"zstd", b"lz4")


def _decode_chunk(data: bytes, pos: int) -> tuple[list[Any], int] | None:
    """Decode the chunk at ``pos`` with CRC checks; its records and the end offset, or None."""
    length = int.from_bytes(data[pos + 1 : pos + 9], "little")
    body = data[pos + 9 : pos + 9 + length]
    try:
        chunk = _parse_chunk(body)
        records = breakup_chunk(chunk, validate_crc=True)
    except Exception:  # noqa: BLE001 - any failure means this chunk is damaged
        return None
    return records, pos + 9 + length


def _resync(data: bytes, start: int) -> int | None:
    """Offset of the next chunk that decodes with a valid CRC after ``start``, or None."""
    p = start
    while True:
        p = data.find(bytes([_OP_CHUNK]), p)
        if p < 0:
            return None
        if _plausible_chunk_at(data, p) and _decode_chunk(data, p) is not None:
            return p
        p += 1


def _scan(path: Path, data: bytes) -> FlightLog:
    rec = Recovery(len(data), clean=False, reader="scan")
    col = _Collector()
    if data.startswith(MAGIC):
        pos = len(MAGIC)
    else:
        rec.notes.append("the file does not start with the MCAP magic")
        nxt = _resync(data, 0)
        if nxt is None:
            raise LogReadError("not an MCAP file and no readable chunk found in it")
        rec.lost.append(LostSpan(0, nxt, "damaged start of file"))
        pos = nxt
    footer_seen = False
    n = len(data)
    while pos < n:
        if pos + 9 > n:
            rec.truncated = True
            rec.lost.append(LostSpan(pos, n, "incomplete record at the end of the file"))
            break
        op = data[pos]
        length = int.from_bytes(data[pos + 1 : pos + 9], "little")
        end = pos + 9 + length
        if op not in _KNOWN_OPS or end > n:
            cut_record = op in _KNOWN_OPS and end > n
            nxt = _resync(data, pos + 1)
            if nxt is None:
                if cut_record:
                    rec.truncated = True
                    reason = "record cut short by the end of the file"
                    if op == _OP_CHUNK:
                        reason = "last chunk cut short by the end of the file"
                else:
                    reason = "damaged bytes up to the end of the file"
                    rec.truncated = True
                times = _chunk_times(data[pos + 9 :]) if op == _OP_CHUNK else None
                rec.lost.append(LostSpan(pos, n, reason, *(times or (None, None))))
                break
            rec.lost.append(LostSpan(pos, nxt, "damaged record (bad opcode or length); resynchronised on the next chunk"))
            pos = nxt
            continue
        body = data[pos + 9 : end]
        if op == _OP_CHUNK:
            got = _decode_chunk(data, pos)
            if got is None:
                times = _chunk_times(body)
                rec.lost.append(LostSpan(pos, end, "chunk failed its CRC or did not decompress", *(times or (None, None))))
            else:
                rec.chunks_ok += 1
                for r in got[0]:
                    col.add(r)
        elif op in (_OP_HEADER, _OP_SCHEMA, _OP_CHANNEL, _OP_MESSAGE, _OP_METADATA):
            try:
                stream = ReadDataStream(io.BytesIO(body))
                if op == _OP_HEADER:
                    parsed: Any = Header.read(stream)
                elif op == _OP_SCHEMA:
                    parsed = Schema.read(stream)
                elif op == _OP_CHANNEL:
                    parsed = Channel.read(stream)
                elif op == _OP_MESSAGE:
                    parsed = Message.read(stream, length)
                else:
                    parsed = Metadata.read(stream)
                col.add(parsed)
            except Exception:  # noqa: BLE001 - a damaged record is skipped and reported
                rec.lost.append(LostSpan(pos, end, f"damaged record (opcode {op})"))
        elif op == _OP_FOOTER:
            footer_seen = True
            break
        pos = end
    if not footer_seen and not rec.truncated:
        rec.truncated = True
    if not col.library:
        rec.notes.append("the header was lost")
    return col.build(path, rec)


def read_log(path: str | Path) -> FlightLog:
    """Read a flight log; recover what decodes from a damaged one (see :class:`Recovery`)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise LogReadError(f"cannot read {p}: {e.strerror or e}") from None
    if not data:
        raise LogReadError(f"{p} is empty (0 bytes): nothing was logged")
    if len(data) < len(MAGIC) or (not data.startswith(MAGIC) and MAGIC not in data[:4096] and _resync(data, 0) is None):
        raise LogReadError(f"{p} is not an MCAP file (no MCAP magic and no readable chunk)")
    try:
        return _read_clean(p, len(data))
    except Exception:  # noqa: BLE001 - any failure of the strict reader falls back to the scan
        return _scan(p, data)


def iter_messages(log: FlightLog, topics: list[str] | None = None) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """(topic, log_time_ns, message) over the chosen topics, in log-time order."""
    items: list[tuple[int, str, dict[str, Any]]] = []
    for name, td in log.topics.items():
        if topics is None or name in topics:
            items.extend((t, name, m) for t, m in zip(td.log_time_ns, td.messages, strict=True))
    items.sort(key=lambda x: x[0])
    for t, name, m in items:
        yield name, t, m

"""Hostile payloads for aerial_interfaces.bus.decode_json_object, the decoder every bus subscriber uses: each
is a PayloadError naming the problem and its DropReason, never another exception (a RecursionError
or an OverflowError would kill the subscriber thread, as a 5,000-deep array killed the arm
emulator). The decoders of each intake classify field faults (missing_field, wrong_type, bad_value)
and IntakeDrops counts them per intake per reason."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aerial_interfaces.arm_protocol import (
    CommandRejected,
    decode_command,
    decode_info,
    decode_state,
)
from aerial_interfaces.bus import (
    DROP_REASONS,
    Clock,
    DropReason,
    IntakeDrops,
    PayloadError,
    decode_json_object,
    encode_intake_drops,
)
from aerial_interfaces.lockstep import decode_clock_tick, decode_turn_ack

MIB = 1 << 20
DEEP = 5000


def _refused(payload: bytes, reason: str | None = None) -> str:
    with pytest.raises(PayloadError) as info:
        decode_json_object(payload, "uav1/arms/left/command")
    msg = str(info.value)
    assert msg.startswith("uav1/arms/left/command: ")
    assert isinstance(info.value.drop_reason, DropReason)
    if reason is not None:
        assert info.value.drop_reason == reason, msg
    return msg


@pytest.mark.parametrize("payload", [
    b"[" * DEEP + b"]" * DEEP,
    b'{"a":' * DEEP + b"1" + b"}" * DEEP,
    b'{"a":' + b"[" * DEEP + b"]" * DEEP + b"}",
    b'{"a":' * DEEP + b"NaN" + b"}" * DEEP,  # orjson refuses NaN: the json fallback recurses
    b"[" * DEEP,  # unterminated as well
], ids=["list", "dict", "list-in-dict", "dict-with-nan", "unterminated"])
def test_deep_nesting_is_refused(payload: bytes) -> None:
    assert "nested too deeply" in _refused(payload, "too_deep")


def test_deep_nesting_through_the_arm_decoders() -> None:
    payload = b"[" * DEEP + b"]" * DEEP
    with pytest.raises(CommandRejected) as info:
        decode_command(payload, "cmd")
    assert info.value.reason == "malformed" and "nested too deeply" in str(info.value)
    assert info.value.drop_reason == "too_deep"
    with pytest.raises(PayloadError, match="nested too deeply"):
        decode_state(payload, "state")


def test_moderate_nesting_is_still_json() -> None:
    obj = decode_json_object(b'{"a":' + b"[" * 500 + b"]" * 500 + b"}", "k")
    assert isinstance(obj["a"], list)


@pytest.mark.parametrize("payload", [
    b'{"pad": "' + b"x" * (2 * MIB) + b'"}',
    b" " * (2 * MIB) + b"{}",
    b"[" * (2 * MIB),
])
def test_over_1_mib_is_refused_before_parsing(payload: bytes) -> None:
    msg = _refused(payload, "too_large")
    assert "too large" in msg and f"{len(payload)} bytes" in msg
    assert f"cap of {MIB} bytes = 1 MiB" in msg
    assert "too large" in _refused(memoryview(payload))  # as subscribers pass it


def test_exactly_1_mib_is_parsed() -> None:
    head, tail = b'{"pad": "', b'"}'
    payload = head + b"x" * (MIB - len(head) - len(tail)) + tail
    assert len(payload) == MIB
    assert len(decode_json_object(payload, "k")["pad"]) == MIB - len(head) - len(tail)


@pytest.mark.parametrize("payload", [b"\xff\xfe\x00", b'{"a": "\xc3\x28"}', b'{"a": 1}\x80'])
def test_invalid_utf8_is_refused(payload: bytes) -> None:
    assert "not valid UTF-8" in _refused(payload, "not_utf8")


def test_empty_payload_is_refused() -> None:
    assert _refused(b"", "empty") == "uav1/arms/left/command: payload is empty (not JSON)"
    assert "empty" in _refused(bytearray())


@pytest.mark.parametrize("literal", [b"NaN", b"Infinity", b"-Infinity"])
def test_bare_nan_and_infinity_are_refused(literal: bytes) -> None:
    assert _refused(literal, "non_finite").endswith(
        f"payload must be finite, got {float(literal)!r} (a {literal.decode()} literal: JSON has none)")


@pytest.mark.parametrize("literal", [b"NaN", b"Infinity", b"-Infinity"])
def test_nan_and_infinity_anywhere_are_non_finite(literal: bytes) -> None:
    # JSON has no such literal and no process sends one: refused before any field is read, in a
    # field the decoder reads or one it ignores; the message names the first one
    for payload, field in ((b'{"seq": 1, "stamp": 0, "position": [0, ' + literal + b", 0, 0]}", "'position'[1]"),
                           (b'{"seq": 1, "stamp": ' + literal + b', "position": [0, 0, 0, 0]}', "'stamp'"),
                           (b'{"seq": 1, "stamp": 0, "position": [0, 0, 0, 0], "x": [{"y": ' + literal
                            + b'}], "z": NaN}', "'x'[0].'y'")):
        assert f"field {field} must be finite, got {float(literal)!r}" in _refused(payload, "non_finite")
        with pytest.raises(CommandRejected) as info:
            decode_command(payload, "cmd")
        assert info.value.reason == "non_finite" and info.value.drop_reason == "non_finite"


@pytest.mark.parametrize("digits", ["1" * 400, "-" + "9" * 400, "7" * 5000])
def test_a_huge_integer_is_refused(digits: str) -> None:
    n = len(digits.lstrip("-"))
    expected = f"payload has an integer too large for a number ({n} digits)"
    assert _refused(digits.encode(), "huge_number").endswith(expected)
    for payload in (b'{"seq": 1, "stamp": ' + digits.encode() + b', "position": [0, 0, 0, 0]}',
                    b'{"seq": ' + digits.encode() + b', "stamp": 0, "position": [0, 0, 0, 0]}',
                    b'{"a": [0, {"b": ' + digits.encode() + b"}]}"):
        assert _refused(payload, "huge_number").endswith(expected)
        with pytest.raises(CommandRejected, match="integer too large"):
            decode_command(payload, "cmd")  # never an OverflowError from float()


def test_large_integers_that_fit_a_float_are_read() -> None:
    # over 64 bits (orjson refuses or reads as float) but up to 308 digits: a number
    obj = decode_json_object(b'{"a": ' + b"9" * 30 + b', "b": ' + b"1" * 308 + b"}", "k")
    assert obj["a"] == pytest.approx(1e30) and math.isfinite(float(obj["b"]))


@pytest.mark.parametrize("literal", [b"1e400", b"-1e400", b"1" * 400 + b".5", b"9" * 400 + b"e-5"])
def test_a_number_that_overflows_a_double_is_refused(literal: bytes) -> None:
    for payload in (literal, b'{"seq": 1, "stamp": ' + literal + b', "position": [0, 0, 0, 0]}'):
        assert "number too large for a double" in _refused(payload, "huge_number")


@pytest.mark.parametrize("payload, problem, reason", [
    (b"not json", "not JSON", "not_json"),
    (b'{"a": 1', "not JSON", "not_json"),
    (b"[0, 0, 0, 0]", "must be a JSON object, got list", "not_object"),
    (b'"text"', "must be a JSON object, got str", "not_object"),
    (b"null", "must be a JSON object, got NoneType", "not_object"),
    (b"1" * 400, "integer too large", "huge_number"),
])
def test_other_bad_payloads_are_named(payload: bytes, problem: str, reason: str) -> None:
    assert problem in _refused(payload, reason)


_COMMAND = {"seq": 1, "stamp": 0.5, "position": [0.0, 1.5, 0.0, 0.0]}
_STATUS = {"mode": "hold", "watchdog": True, "clamped": [False] * 4, "at_stop": [False] * 4,
           "counters": {"accepted": 0}, "clock": "wall"}
_STATE = {"seq": 3, "stamp": 0.5, "side": "left", "position": [0.0] * 4, "velocity": [0.0] * 4,
          "load": [0.0] * 4, "status": _STATUS}


def _reason(decode, obj: dict) -> str:
    with pytest.raises(PayloadError) as info:
        decode(json.dumps(obj).encode())
    return info.value.drop_reason


@pytest.mark.parametrize("field, value, reason", [
    ("seq", None, "missing_field"), ("seq", "1", "wrong_type"), ("seq", -1, "bad_value"),
    ("seq", True, "wrong_type"), ("stamp", None, "missing_field"), ("stamp", "0", "wrong_type"),
    ("position", None, "missing_field"), ("position", {"a": 1}, "wrong_type"),
    ("position", [0, "x", 0, 0], "wrong_type"), ("position", [0, 0, 0], "bad_value"),
    ("velocity", [0, 0], "bad_value"),
])
def test_command_field_faults_are_classified(field: str, value, reason: str) -> None:
    obj = {k: v for k, v in _COMMAND.items() if k != field}
    if value is not None:
        obj[field] = value
    assert _reason(decode_command, obj) == reason
    state = {k: v for k, v in _STATE.items() if k != field}  # a state requires a velocity too
    if value is not None:
        state[field] = value
    assert _reason(decode_state, state) == reason


@pytest.mark.parametrize("field, value, reason", [
    ("status", None, "missing_field"), ("status", [1], "wrong_type"), ("side", 1, "wrong_type"),
    ("load", None, "missing_field"), ("status.mode", None, "missing_field"),
    ("status.mode", "run", "bad_value"), ("status.mode", 1, "wrong_type"),
    ("status.watchdog", "yes", "wrong_type"), ("status.counters", {"a": -1}, "bad_value"),
    ("status.counters", {"a": "1"}, "wrong_type"), ("status.clamped", [True], "bad_value"),
])
def test_state_field_faults_are_classified(field: str, value, reason: str) -> None:
    obj = json.loads(json.dumps(_STATE))
    target, name = (obj["status"], field.split(".")[1]) if "." in field else (obj, field)
    target.pop(name)
    if value is not None:
        target[name] = value
    assert _reason(decode_state, obj) == reason


def test_clock_and_ack_field_faults_are_classified() -> None:
    clock = Clock()
    assert _reason(clock.on_clock_sample, {"speed": 1.0}) == "missing_field"
    assert _reason(clock.on_clock_sample, {"sim_time_s": "1"}) == "wrong_type"
    assert _reason(clock.on_clock_sample, {"sim_time_s": 1.0, "speed": -1.0}) == "bad_value"
    tick = {"sim_time_s": 1.0, "lockstep": True}
    with pytest.raises(PayloadError) as info:
        decode_clock_tick({**tick, "acks": [1]})
    assert info.value.drop_reason == "wrong_type"
    with pytest.raises(PayloadError) as info:
        decode_clock_tick({"lockstep": True})
    assert info.value.drop_reason == "missing_field"
    assert _reason(decode_turn_ack, {}) == "missing_field"
    assert _reason(decode_turn_ack, {"sim_time_s": [0]}) == "wrong_type"
    assert _reason(decode_turn_ack, {"sim_time_s": 0, "mavlink": {"system_id": 1, "component_id": 1}}) == "missing_field"
    assert _reason(decode_turn_ack, {"sim_time_s": 0, "arm_state_seq": {"left": -2}}) == "bad_value"
    assert _reason(decode_info, {"namespace": "uav1"}) == "missing_field"


def test_intake_drops_count_per_intake_per_reason() -> None:
    drops = IntakeDrops()
    for payload in (b"", b"[", b"[1]", b"{\"a\": NaN}", b"[" * DEEP):
        try:
            decode_json_object(payload, "k")
        except PayloadError as exc:
            drops.drop("clock", exc)
    drops.count("arm_state", DropReason.WRONG_TYPE)
    drops.drop("arm_state", CommandRejected("stale_seq", "k: seq 1 is not above 2"))
    assert drops.snapshot() == {
        "arm_state": {"wrong_type": 1, "bad_value": 1},
        "clock": {"empty": 1, "too_deep": 1, "non_finite": 1, "not_json": 1, "not_object": 1},
    }
    assert drops.total() == 7
    assert json.loads(encode_intake_drops("companion", drops)) == {
        "process": "companion", "reasons": list(DROP_REASONS), "dropped": drops.snapshot()}
    assert set(DROP_REASONS) == {r.value for r in DropReason} and len(DROP_REASONS) == 11


def _dict_or_payload_error(payload) -> None:
    try:
        obj = decode_json_object(payload, "k")
    except PayloadError as exc:
        # a payload fault, or (a NaN or Infinity literal) the first non-finite field named
        assert str(exc).startswith("k: payload ") or exc.drop_reason == "non_finite", str(exc)
        assert exc.drop_reason in DROP_REASONS
    else:
        assert isinstance(obj, dict)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=2048))
def test_random_bytes_are_a_dict_or_a_payload_error(payload: bytes) -> None:
    _dict_or_payload_error(payload)
    _dict_or_payload_error(b"{" + payload)
    _dict_or_payload_error(b'{"a": ' + payload + b"}")


json_values = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers() | st.text(max_size=8),
    lambda children: st.lists(children, max_size=4)
    | st.dictionaries(st.text(max_size=4), children, max_size=4),
    max_leaves=30,
)


@settings(max_examples=200, deadline=None)
@given(json_values, st.integers(min_value=0, max_value=6000), st.binary(max_size=16))
def test_json_mutations_are_a_dict_or_a_payload_error(value, depth: int, junk: bytes) -> None:
    text = json.dumps(value).encode()  # NaN/Infinity literals and big integers included
    _dict_or_payload_error(text)
    _dict_or_payload_error(b'{"a": ' + text + b"}")
    _dict_or_payload_error(b'{"a": ' + b"[" * depth + text + b"]" * depth + b"}")
    _dict_or_payload_error(b'{"a": ' + b"[" * depth + text + junk)
    cut = text[: len(text) // 2]
    _dict_or_payload_error(b'{"a": ' + cut + b"}")


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(st.sampled_from([b"[", b'{"k":', b"]", b"}", b"NaN", b"1", b",", b" "]),
                min_size=1, max_size=8000))
def test_random_bracket_soup_is_a_dict_or_a_payload_error(parts: list[bytes]) -> None:
    _dict_or_payload_error(b"".join(parts))

"""Hostile payloads for aerial_interfaces.bus.decode_json_object, the decoder every bus subscriber uses: each
is a PayloadError naming the problem, never another exception (a RecursionError or an
OverflowError would kill the subscriber thread, as a 5,000-deep array killed the arm emulator)."""

from __future__ import annotations

import json
import math

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from aerial_interfaces.arm_protocol import CommandRejected, decode_command, decode_state
from aerial_interfaces.bus import PayloadError, decode_json_object

MIB = 1 << 20
DEEP = 5000


def _refused(payload: bytes) -> str:
    with pytest.raises(PayloadError) as info:
        decode_json_object(payload, "uav1/arms/left/command")
    msg = str(info.value)
    assert msg.startswith("uav1/arms/left/command: ")
    return msg


@pytest.mark.parametrize("payload", [
    b"[" * DEEP + b"]" * DEEP,
    b'{"a":' * DEEP + b"1" + b"}" * DEEP,
    b'{"a":' + b"[" * DEEP + b"]" * DEEP + b"}",
    b'{"a":' * DEEP + b"NaN" + b"}" * DEEP,  # orjson refuses NaN: the json fallback recurses
    b"[" * DEEP,  # unterminated as well
], ids=["list", "dict", "list-in-dict", "dict-with-nan", "unterminated"])
def test_deep_nesting_is_refused(payload: bytes) -> None:
    assert "nested too deeply" in _refused(payload)


def test_deep_nesting_through_the_arm_decoders() -> None:
    payload = b"[" * DEEP + b"]" * DEEP
    with pytest.raises(CommandRejected) as info:
        decode_command(payload, "cmd")
    assert info.value.reason == "malformed" and "nested too deeply" in str(info.value)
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
    msg = _refused(payload)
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
    assert "not valid UTF-8" in _refused(payload)


def test_empty_payload_is_refused() -> None:
    assert _refused(b"") == "uav1/arms/left/command: payload is empty (not JSON)"
    assert "empty" in _refused(bytearray())


@pytest.mark.parametrize("literal", [b"NaN", b"Infinity", b"-Infinity"])
def test_bare_nan_and_infinity_are_refused(literal: bytes) -> None:
    assert _refused(literal).endswith("payload must be a JSON object, got float")


@pytest.mark.parametrize("literal", [b"NaN", b"Infinity", b"-Infinity"])
def test_nan_and_infinity_in_an_object_are_named_by_the_field_readers(literal: bytes) -> None:
    # read (Python's json does), then refused field by field as non_finite
    payload = b'{"seq": 1, "stamp": 0, "position": [0, ' + literal + b", 0, 0]}"
    obj = decode_json_object(payload, "k")
    assert not math.isfinite(obj["position"][1])
    with pytest.raises(CommandRejected) as info:
        decode_command(payload, "cmd")
    assert info.value.reason == "non_finite"
    assert "field 'position'[1] must be finite" in str(info.value)
    with pytest.raises(PayloadError, match="field 'stamp' must be finite"):
        decode_command(b'{"seq": 1, "stamp": ' + literal + b', "position": [0, 0, 0, 0]}')


@pytest.mark.parametrize("digits", ["1" * 400, "-" + "9" * 400, "7" * 5000])
def test_a_huge_integer_is_refused(digits: str) -> None:
    n = len(digits.lstrip("-"))
    expected = f"payload has an integer too large for a number ({n} digits)"
    assert _refused(digits.encode()).endswith(expected)
    for payload in (b'{"seq": 1, "stamp": ' + digits.encode() + b', "position": [0, 0, 0, 0]}',
                    b'{"seq": ' + digits.encode() + b', "stamp": 0, "position": [0, 0, 0, 0]}',
                    b'{"a": [0, {"b": ' + digits.encode() + b"}]}"):
        assert _refused(payload).endswith(expected)
        with pytest.raises(CommandRejected, match="integer too large"):
            decode_command(payload, "cmd")  # never an OverflowError from float()


def test_large_integers_that_fit_a_float_are_read() -> None:
    # over 64 bits (orjson refuses or reads as float) but up to 308 digits: a number
    obj = decode_json_object(b'{"a": ' + b"9" * 30 + b', "b": ' + b"1" * 308 + b"}", "k")
    assert obj["a"] == pytest.approx(1e30) and math.isfinite(float(obj["b"]))


@pytest.mark.parametrize("payload, problem", [
    (b"not json", "not JSON"),
    (b'{"a": 1', "not JSON"),
    (b"[0, 0, 0, 0]", "must be a JSON object, got list"),
    (b'"text"', "must be a JSON object, got str"),
    (b"null", "must be a JSON object, got NoneType"),
])
def test_other_bad_payloads_are_named(payload: bytes, problem: str) -> None:
    assert problem in _refused(payload)


def _dict_or_payload_error(payload) -> None:
    try:
        obj = decode_json_object(payload, "k")
    except PayloadError as exc:
        assert str(exc).startswith("k: payload ")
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

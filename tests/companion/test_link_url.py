"""MAVSDK-style MAVLink URLs: the valid forms and exact messages for malformed ones."""

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerial_interfaces.px4_modes import (
    UnknownModeError,
    custom_mode_of,
    main_sub_of,
    mode_name,
    resolve_mode_name,
)
from companion.link.url import ALLOWED_FORMS, LinkUrl, LinkUrlError, parse_link_url


@pytest.mark.parametrize(
    ("url", "expected", "device"),
    [
        ("udpin://0.0.0.0:14540", LinkUrl("udpin", "0.0.0.0", 14540), "udpin:0.0.0.0:14540"),
        ("udpin://:14540", LinkUrl("udpin", "0.0.0.0", 14540), "udpin:0.0.0.0:14540"),
        ("udp://:14540", LinkUrl("udpin", "0.0.0.0", 14540), "udpin:0.0.0.0:14540"),
        ("udpout://127.0.0.1:14580", LinkUrl("udpout", "127.0.0.1", 14580), "udpout:127.0.0.1:14580"),
        ("tcpout://localhost:5760", LinkUrl("tcpout", "localhost", 5760), "tcp:localhost:5760"),
        ("tcp://drone-1.local:5760", LinkUrl("tcpout", "drone-1.local", 5760), "tcp:drone-1.local:5760"),
        ("tcpin://0.0.0.0:5760", LinkUrl("tcpin", "0.0.0.0", 5760), "tcpin:0.0.0.0:5760"),
        ("UDPIN://127.0.0.1:1", LinkUrl("udpin", "127.0.0.1", 1), "udpin:127.0.0.1:1"),
        ("serial:///dev/ttyUSB0:921600", LinkUrl("serial", device="/dev/ttyUSB0", baud=921600), "/dev/ttyUSB0"),
        ("serial://COM3:57600", LinkUrl("serial", device="COM3", baud=57600), "COM3"),
    ],
)
def test_valid_urls(url, expected, device):
    parsed = parse_link_url(url)
    assert parsed == expected
    assert parsed.mavutil_device == device
    assert parse_link_url(str(parsed)) == parsed  # canonical form round-trips


@pytest.mark.parametrize(
    ("url", "reason"),
    [
        ("", "it is empty"),
        ("127.0.0.1:14540", "it has no scheme (expected SCHEME://...)"),
        ("udpin://0.0.0.0:14540 ", "it contains white space"),
        ("http://1.2.3.4:80", "unknown scheme 'http'"),
        ("udpin://", "the address is missing (expected HOST:PORT)"),
        ("udpin://0.0.0.0", "the port is missing (expected HOST:PORT)"),
        ("udpin://0.0.0.0:", "the port is missing (expected HOST:PORT)"),
        ("udpin://0.0.0.0:abc", "port 'abc' is not a number"),
        ("udpin://0.0.0.0:-1", "port '-1' is not a number"),
        ("udpin://0.0.0.0:0", "port 0 is out of range (1 to 65535)"),
        ("udpout://1.2.3.4:70000", "port 70000 is out of range (1 to 65535)"),
        ("udpout://:14540", "udpout:// needs the remote host (e.g. udpout://127.0.0.1:14540)"),
        ("tcpout://:5760", "tcpout:// needs the remote host (e.g. tcpout://127.0.0.1:5760)"),
        ("udpin://300.1.1.1:14540", "host '300.1.1.1' is not a valid IPv4 address"),
        ("udpin://1.2.3:14540", "host '1.2.3' is not a valid IPv4 address"),
        ("udpin://bad_host:14540", "host 'bad_host' is not a host name or an IPv4 address"),
        ("udpin://[::1]:14540", "IPv6 addresses are not supported; use an IPv4 address or a host name"),
        ("udpin://0.0.0.0:14540/x", "a network URL has no path, query or user (expected HOST:PORT)"),
        ("serial:///dev/ttyUSB0", "the baud rate is missing (expected serial:///dev/ttyUSB0:921600)"),
        ("serial://:57600", "the serial device is missing (expected serial:///dev/ttyUSB0:921600)"),
        ("serial://ttyUSB0:57600", "serial device 'ttyUSB0' is not an absolute device path or COMn"),
        ("serial:///dev/ttyUSB0:fast", "baud rate 'fast' is not a positive integer"),
        ("serial:///dev/ttyUSB0:0", "baud rate '0' is not a positive integer"),
    ],
)
def test_malformed_urls_exact_messages(url, reason):
    with pytest.raises(LinkUrlError) as info:
        parse_link_url(url)
    assert str(info.value) == f"MAVLink URL {url!r} is not valid: {reason}. Allowed forms: {ALLOWED_FORMS}"
    assert info.value.reason == reason
    assert "udpin://HOST:PORT" in str(info.value) and "serial:///dev/ttyUSB0:BAUD" in str(info.value)


def test_px4_modes_round_trip_and_notes_values():
    # The values of /work/shared/PX4-NOTES.md.
    assert custom_mode_of("OFFBOARD") == 0x60000
    assert custom_mode_of("AUTO.TAKEOFF") == 0x2040000
    assert custom_mode_of("AUTO.LOITER") == 0x3040000
    assert custom_mode_of("AUTO.LAND") == 0x6040000
    assert main_sub_of("posctl") == (3, 0)
    assert resolve_mode_name("hold") == "AUTO.LOITER"
    assert mode_name(0x40000) == "AUTO.MISSION"  # AUTO with sub mode 0
    assert mode_name(0x7F0000) == "UNKNOWN(0x7f0000)"
    for name in ("MANUAL", "ALTCTL", "POSCTL", "AUTO.RTL", "AUTO.PRECLAND", "ACRO", "STABILIZED"):
        assert mode_name(custom_mode_of(name)) == name
    with pytest.raises(UnknownModeError, match=r"unknown PX4 mode 'FLY'; valid modes: MANUAL, ALTCTL"):
        resolve_mode_name("FLY")


@settings(max_examples=200, deadline=None)
@given(st.text(max_size=40))
def test_any_text_parses_or_gives_a_link_url_error(text):
    try:
        parsed = parse_link_url(text)
    except LinkUrlError as exc:
        assert str(exc).startswith(f"MAVLink URL {text!r} is not valid: ")
    else:
        assert parse_link_url(str(parsed)) == parsed


@settings(max_examples=100, deadline=None)
@given(st.sampled_from(["udpin", "udpout", "tcpout", "tcpin"]),
       st.lists(st.integers(0, 255), min_size=4, max_size=4), st.integers(1, 65535))
def test_every_ipv4_and_port_round_trips(scheme, octets, port):
    host = ".".join(map(str, octets))
    parsed = parse_link_url(f"{scheme}://{host}:{port}")
    assert (parsed.scheme, parsed.host, parsed.port) == (scheme, host, port)

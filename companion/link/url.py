"""MAVLink connection URLs, spelled as MAVSDK spells them, parsed into a :class:`LinkUrl`.

Allowed forms (HOST is an IPv4 address or a host name; pymavlink's transports are IPv4 only):

* ``udpin://HOST:PORT``: listen on a local UDP port; replies go to whoever sent last
  (``udpin://0.0.0.0:14540`` is how MAVSDK talks to PX4 SITL's API instance);
* ``udpout://HOST:PORT``: send to a remote UDP port (the vehicle then answers our source port);
* ``tcpout://HOST:PORT``: connect to a TCP server; ``tcpin://HOST:PORT``: accept one;
* ``serial:///dev/ttyUSB0:921600``: a serial device and its baud rate (``serial://COM3:57600``
  on Windows);
* legacy aliases kept by MAVSDK: ``udp://`` = ``udpin://`` and ``tcp://`` = ``tcpout://``.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from companion.errors import CompanionError

__all__ = ["ALLOWED_FORMS", "LinkUrl", "LinkUrlError", "parse_link_url"]

ALLOWED_FORMS = (
    "udpin://HOST:PORT, udpout://HOST:PORT, tcpout://HOST:PORT, tcpin://HOST:PORT, "
    "serial:///dev/ttyUSB0:BAUD (udp:// and tcp:// are legacy aliases of udpin:// and tcpout://)"
)

_NETWORK_SCHEMES = {"udpin": "udpin", "udpout": "udpout", "tcpout": "tcpout", "tcpin": "tcpin",
                    "udp": "udpin", "tcp": "tcpout"}
# Where a host may be left out ("udpin://:14540"), it means every local interface.
_LISTENING = {"udpin", "tcpin"}
_HOSTNAME_RE = re.compile(r"^(?=.{1,253}$)[A-Za-z0-9](?:[A-Za-z0-9\-]{0,61}[A-Za-z0-9])?"
                          r"(?:\.[A-Za-z0-9](?:[A-Za-z0-9\-]{0,61}[A-Za-z0-9])?)*$")
_SERIAL_RE = re.compile(r"^(?P<device>/[^\s:]+|COM[0-9]+)$")


class LinkUrlError(CompanionError, ValueError):
    """A MAVLink URL is malformed; the message names the URL and lists the allowed forms."""

    def __init__(self, url: str, reason: str) -> None:
        self.url = url
        self.reason = reason
        super().__init__(f"MAVLink URL {url!r} is not valid: {reason}. Allowed forms: {ALLOWED_FORMS}")


@dataclass(frozen=True)
class LinkUrl:
    """A parsed MAVLink URL.

    ``scheme`` is canonical (``udpin``, ``udpout``, ``tcpout``, ``tcpin`` or ``serial``; the legacy
    aliases are resolved). Network URLs have ``host`` and ``port``; serial URLs ``device`` and
    ``baud`` (bit/s).
    """

    scheme: str
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    @property
    def is_serial(self) -> bool:
        return self.scheme == "serial"

    @property
    def mavutil_device(self) -> str:
        """The device string :func:`pymavlink.mavutil.mavlink_connection` expects."""
        if self.is_serial:
            return self.device
        prefix = {"udpin": "udpin", "udpout": "udpout", "tcpout": "tcp", "tcpin": "tcpin"}[self.scheme]
        return f"{prefix}:{self.host}:{self.port}"

    def __str__(self) -> str:
        if self.is_serial:
            return f"serial://{self.device}:{self.baud}"
        return f"{self.scheme}://{self.host}:{self.port}"


def _parse_port(url: str, text: str) -> int:
    if not text:
        raise LinkUrlError(url, "the port is missing (expected HOST:PORT)")
    if not text.isdigit():
        raise LinkUrlError(url, f"port {text!r} is not a number")
    port = int(text)
    if not 1 <= port <= 65535:
        raise LinkUrlError(url, f"port {port} is out of range (1 to 65535)")
    return port


def _parse_network(url: str, scheme: str, rest: str) -> LinkUrl:
    if rest.startswith("[") or rest.count(":") > 1:
        raise LinkUrlError(url, "IPv6 addresses are not supported; use an IPv4 address or a host name")
    if "/" in rest or "?" in rest or "@" in rest:
        raise LinkUrlError(url, "a network URL has no path, query or user (expected HOST:PORT)")
    if ":" not in rest:
        raise LinkUrlError(url, "the port is missing (expected HOST:PORT)")
    host, port_text = rest.rsplit(":", 1)
    if host and not _HOSTNAME_RE.match(host):
        raise LinkUrlError(url, f"host {host!r} is not a host name or an IPv4 address")
    if host and all(part.isdigit() for part in host.split(".")):
        parts = host.split(".")
        if len(parts) != 4 or any(int(p) > 255 for p in parts):
            raise LinkUrlError(url, f"host {host!r} is not a valid IPv4 address")
    port = _parse_port(url, port_text)
    if not host:
        if scheme not in _LISTENING:
            raise LinkUrlError(url, f"{scheme}:// needs the remote host (e.g. {scheme}://127.0.0.1:{port})")
        host = "0.0.0.0"
    return LinkUrl(scheme=scheme, host=host, port=port)


def _parse_serial(url: str, rest: str) -> LinkUrl:
    if ":" not in rest:
        raise LinkUrlError(url, "the baud rate is missing (expected serial:///dev/ttyUSB0:921600)")
    device, baud_text = rest.rsplit(":", 1)
    if not device:
        raise LinkUrlError(url, "the serial device is missing (expected serial:///dev/ttyUSB0:921600)")
    if not _SERIAL_RE.match(device):
        raise LinkUrlError(url, f"serial device {device!r} is not an absolute device path or COMn")
    if not baud_text.isdigit() or int(baud_text) == 0:
        raise LinkUrlError(url, f"baud rate {baud_text!r} is not a positive integer")
    return LinkUrl(scheme="serial", device=device, baud=int(baud_text))


def parse_link_url(url: str) -> LinkUrl:
    """Parse a MAVSDK-style connection URL; raise :class:`LinkUrlError` on any mistake."""
    if not isinstance(url, str) or not url.strip():
        raise LinkUrlError(str(url), "it is empty")
    if url != url.strip() or any(c.isspace() for c in url):
        raise LinkUrlError(url, "it contains white space")
    if "://" not in url:
        raise LinkUrlError(url, "it has no scheme (expected SCHEME://...)")
    scheme, rest = url.split("://", 1)
    scheme_l = scheme.lower()
    if scheme_l == "serial":
        return _parse_serial(url, rest)
    if scheme_l not in _NETWORK_SCHEMES:
        raise LinkUrlError(url, f"unknown scheme {scheme!r}")
    if not rest:
        raise LinkUrlError(url, "the address is missing (expected HOST:PORT)")
    return _parse_network(url, _NETWORK_SCHEMES[scheme_l], rest)

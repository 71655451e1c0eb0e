"""Connection strings and loopback ports.

One parser for every MAVLink endpoint the project is told about (``slalom run --connect``,
the PX4 link, ``slalom sitl --link``). It reads both spellings:

* pymavlink's ``SCHEME:HOST:PORT`` (``udp``/``udpin``, ``udpout``, ``udpbcast``, ``tcp`` =
  connect out, ``tcpin``) and a serial device ``/dev/ttyX[:BAUD]``, ``/dev/ttyX,BAUD``,
  ``COM3[,BAUD]``;
* MAVSDK's ``SCHEME://HOST:PORT`` (``udpin``, ``udpout``, ``tcpin``, ``tcpout``) and
  ``serial:///dev/ttyX:BAUD``;

and gives an :class:`Endpoint` that writes either spelling back.

>>> e = parse_endpoint("udp:0.0.0.0:14550")
>>> e
Endpoint(scheme='udpin', host='0.0.0.0', port=14550)
>>> e.pymavlink_url, e.mavsdk_url
('udpin:0.0.0.0:14550', 'udpin://0.0.0.0:14550')
>>> parse_endpoint("tcpout://127.0.0.1:5760").pymavlink_url
'tcp:127.0.0.1:5760'
>>> s = parse_endpoint("/dev/ttyUSB0:57600")
>>> s.device, s.baud, s.pymavlink_url, s.mavsdk_url
('/dev/ttyUSB0', 57600, '/dev/ttyUSB0,57600', 'serial:///dev/ttyUSB0:57600')
>>> parse_endpoint("udpin:127.0.0.1:port")
Traceback (most recent call last):
...
companion.link.urls.EndpointError: the port must be a whole number in 1..65535
>>> free_udp_port() > 0
True
"""

from __future__ import annotations

import socket
from collections.abc import Collection
from dataclasses import dataclass

__all__ = ["MAVSDK_SCHEMES", "SCHEMES", "Endpoint", "EndpointError", "free_udp_port",
           "parse_endpoint"]

SCHEMES = ("udpin", "udpout", "udpbcast", "tcpin", "tcpout", "serial")  # the canonical names
MAVSDK_SCHEMES = ("udpin", "udpout", "tcpin", "tcpout", "serial")  # what MAVSDK can open
# every word accepted before ':' or '://' -> its scheme (pymavlink's udp listens, tcp connects)
_WORDS = {"udp": "udpin", "udpin": "udpin", "udpout": "udpout", "udpbcast": "udpbcast",
          "tcp": "tcpout", "tcpout": "tcpout", "tcpin": "tcpin"}
_PYMAVLINK_WORD = {"udpin": "udpin", "udpout": "udpout", "udpbcast": "udpbcast",
                   "tcpin": "tcpin", "tcpout": "tcp"}
MAX_BAUD = 10_000_000
_SERIAL_PREFIXES = ("/dev/", "COM")


class EndpointError(ValueError):
    """A connection string that is not one: the message is one line saying what is expected."""


@dataclass(frozen=True)
class Endpoint:
    """A checked MAVLink endpoint. ``scheme`` is one of :data:`SCHEMES`; for ``serial``,
    ``host`` is the device and ``port`` the baud rate (0: not given, the device's default)."""

    scheme: str
    host: str
    port: int

    @property
    def device(self) -> str:
        """The serial device (``serial`` only)."""
        return self.host

    @property
    def baud(self) -> int | None:
        """The serial baud rate, None if not given (``serial`` only)."""
        return self.port or None

    @property
    def pymavlink_url(self) -> str:
        """The string ``mavutil.mavlink_connection`` reads as this endpoint (a serial device
        takes ``DEVICE,BAUD``: pymavlink reads any ``:`` as a network address)."""
        if self.scheme == "serial":
            return f"{self.host},{self.port}" if self.port else self.host
        return f"{_PYMAVLINK_WORD[self.scheme]}:{self.host}:{self.port}"

    @property
    def mavsdk_url(self) -> str:
        """The URL MAVSDK's ``add_any_connection`` takes; EndpointError for what it cannot
        open (``udpbcast``, a serial device without a baud rate)."""
        if self.scheme not in MAVSDK_SCHEMES:
            raise EndpointError(f"MAVSDK has no {self.scheme} connection")
        if self.scheme == "serial" and not self.port:
            raise EndpointError("MAVSDK needs the baud rate: serial:///dev/ttyX:BAUD")
        return f"{self.scheme}://{self.host}:{self.port}"

    def __str__(self) -> str:
        return self.pymavlink_url


def expected(schemes: Collection[str] = SCHEMES) -> str:
    """What :func:`parse_endpoint` accepts for ``schemes``, as the end of an error message.

    >>> expected(("udpin", "tcpin"))
    'expected SCHEME:HOST:PORT or SCHEME://HOST:PORT with SCHEME one of udp, udpin, tcpin \
(e.g. udpin:0.0.0.0:14550)'
    """
    words = ", ".join(w for w, s in _WORDS.items() if s in schemes)
    text = (f"expected SCHEME:HOST:PORT or SCHEME://HOST:PORT with SCHEME one of {words} "
            "(e.g. udpin:0.0.0.0:14550)")
    if "serial" in schemes:
        text += ", or a serial device /dev/ttyX:BAUD or serial:///dev/ttyX:BAUD"
    return text


def _number(text: str) -> int | None:
    return int(text) if text.isascii() and text.isdigit() else None


def _serial(device: str, baud_text: str | None) -> Endpoint:
    if not device:
        raise EndpointError("expected a serial device before the baud rate")
    baud = 0
    if baud_text is not None:
        value = _number(baud_text)
        if value is None or not 0 < value <= MAX_BAUD:
            raise EndpointError(f"the baud rate must be a number in 1..{MAX_BAUD}, "
                                f"got {baud_text!r}")
        baud = value
    return Endpoint("serial", device, baud)


def parse_endpoint(text: str, schemes: Collection[str] = SCHEMES, *,
                   port_zero: bool = False) -> Endpoint:
    """``text`` in either spelling, its scheme one of ``schemes``; port 0 (a free port, for a
    server's own sockets) only with ``port_zero``. Raises :class:`EndpointError`.

    A pymavlink serial device takes its baud rate after ``,`` or, when it is a number, after
    the last ``:`` (so ``/dev/serial/by-path/pci-0000:00:14.0-usb-0:2:1.0`` is a device).

    >>> parse_endpoint("serial:///dev/ttyAMA0:921600")
    Endpoint(scheme='serial', host='/dev/ttyAMA0', port=921600)
    >>> parse_endpoint("COM3").baud is None
    True
    >>> parse_endpoint("tcpin:127.0.0.1:0", port_zero=True).port
    0
    >>> parse_endpoint("/dev/ttyS0:57600", ("udpin", "tcpin"))
    Traceback (most recent call last):
    ...
    companion.link.urls.EndpointError: expected SCHEME:HOST:PORT or SCHEME://HOST:PORT with \
SCHEME one of udp, udpin, tcpin (e.g. udpin:0.0.0.0:14550)
    """
    text = text.strip()
    if "://" in text:
        word, _, rest = text.partition("://")
        if word == "serial":
            device, colon, baud = rest.rpartition(":")
            if not colon:
                raise EndpointError("expected serial://DEVICE:BAUD, e.g. "
                                    "serial:///dev/ttyUSB0:57600")
            return _allowed(_serial(device, baud), schemes)
        host, _, port_text = rest.rpartition(":")
        scheme = _WORDS.get(word) if ":" in rest else None
    elif text.startswith(_SERIAL_PREFIXES):
        if "," in text:
            device, _, baud = text.rpartition(",")
            return _allowed(_serial(device, baud), schemes)
        device, colon, baud = text.rpartition(":")
        if colon and _number(baud) is not None:
            return _allowed(_serial(device, baud), schemes)
        return _allowed(_serial(text, None), schemes)
    else:
        parts = text.split(":")
        scheme = _WORDS.get(parts[0]) if len(parts) == 3 else None
        host, port_text = (parts[1], parts[2]) if len(parts) == 3 else ("", "")
    if scheme is None or scheme not in schemes:
        raise EndpointError(expected(schemes))
    if not host:
        raise EndpointError(f"expected a host before the port: {expected(schemes)}")
    port = _number(port_text)
    low = 0 if port_zero else 1
    if port is None or not low <= port <= 65535:
        raise EndpointError(f"the port must be a whole number in {low}..65535")
    return Endpoint(scheme, host, port)


def _allowed(endpoint: Endpoint, schemes: Collection[str]) -> Endpoint:
    if endpoint.scheme not in schemes:
        raise EndpointError(expected(schemes))
    return endpoint


def free_udp_port() -> int:
    """A UDP port free right now on 127.0.0.1 (for a client's ``udpin``)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]

"""The one connection-string parser (companion.link.urls) and its three callers."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.argtypes import InputError
from companion.link.base import LinkError
from companion.link.urls import (
    MAVSDK_SCHEMES,
    SCHEMES,
    Endpoint,
    EndpointError,
    parse_endpoint,
)

NETWORK = [s for s in SCHEMES if s != "serial"]
hosts = st.one_of(
    st.from_regex(r"\A[a-z][a-z0-9.-]{0,20}\Z"),
    st.tuples(*[st.integers(0, 255)] * 4).map(lambda t: ".".join(map(str, t))),
)
ports = st.integers(1, 65535)
devices = st.one_of(st.from_regex(r"\A/dev/tty[A-Za-z0-9_]{1,8}\Z"),
                    st.integers(1, 99).map(lambda n: f"COM{n}"))
bauds = st.sampled_from([9600, 57600, 115200, 921600, 3_000_000])


@st.composite
def endpoints(draw, schemes=SCHEMES):
    scheme = draw(st.sampled_from(schemes))
    if scheme == "serial":
        return Endpoint("serial", draw(devices), draw(bauds))
    return Endpoint(scheme, draw(hosts), draw(ports))


@given(endpoints())
def test_the_pymavlink_spelling_reads_back_as_the_same_endpoint(e):
    assert parse_endpoint(e.pymavlink_url) == e
    assert str(e) == e.pymavlink_url


@given(endpoints(MAVSDK_SCHEMES))
def test_the_mavsdk_spelling_reads_back_as_the_same_endpoint(e):
    assert parse_endpoint(e.mavsdk_url) == e
    assert e.mavsdk_url.startswith(f"{e.scheme}://")


@given(st.text(max_size=40))
def test_any_text_is_an_endpoint_or_one_line_saying_what_is_expected(text):
    try:
        e = parse_endpoint(text)
    except EndpointError as exc:
        message = str(exc)
        assert "\n" not in message
        assert message.startswith(("expected", "the port", "the baud rate"))
    else:
        assert e.scheme in SCHEMES
        assert 0 <= e.port <= 65535 or e.scheme == "serial"


@given(st.sampled_from(NETWORK), hosts, ports)
def test_both_spellings_agree(scheme, host, port):
    word = {"tcpout": "tcp"}.get(scheme, scheme)
    assert parse_endpoint(f"{word}:{host}:{port}") == parse_endpoint(f"{scheme}://{host}:{port}")


@pytest.mark.parametrize(("text", "want"), [
    ("udp:0.0.0.0:14550", Endpoint("udpin", "0.0.0.0", 14550)),
    ("  udpout:10.0.0.2:14580 ", Endpoint("udpout", "10.0.0.2", 14580)),
    ("tcp:127.0.0.1:5760", Endpoint("tcpout", "127.0.0.1", 5760)),
    ("tcpin:0.0.0.0:5760", Endpoint("tcpin", "0.0.0.0", 5760)),
    ("udpbcast:192.168.1.255:14550", Endpoint("udpbcast", "192.168.1.255", 14550)),
    ("udp://0.0.0.0:14540", Endpoint("udpin", "0.0.0.0", 14540)),
    ("/dev/ttyUSB0", Endpoint("serial", "/dev/ttyUSB0", 0)),
    ("/dev/ttyUSB0:57600", Endpoint("serial", "/dev/ttyUSB0", 57600)),
    ("/dev/ttyUSB0,57600", Endpoint("serial", "/dev/ttyUSB0", 57600)),
    ("COM3,115200", Endpoint("serial", "COM3", 115200)),
    ("/dev/serial/by-path/pci-0:14.0-usb-0:2:1.0-port0",
     Endpoint("serial", "/dev/serial/by-path/pci-0:14.0-usb-0:2:1.0-port0", 0)),
    ("serial:///dev/ttyAMA0:921600", Endpoint("serial", "/dev/ttyAMA0", 921600)),
])
def test_accepted_spellings(text, want):
    assert parse_endpoint(text) == want


@pytest.mark.parametrize(("text", "words"), [
    ("foo:bar", "expected SCHEME:HOST:PORT"),
    ("bogus", "expected SCHEME:HOST:PORT"),
    ("udpin:1.2.3.4", "expected SCHEME:HOST:PORT"),
    ("udpin::14550", "expected a host before the port"),
    ("udp://:14540", "expected a host before the port"),
    ("udpin:127.0.0.1:port", "the port must be a whole number in 1..65535"),
    ("udpin:127.0.0.1:0", "the port must be a whole number in 1..65535"),
    ("udpin:127.0.0.1:70000", "the port must be a whole number in 1..65535"),
    ("udpin:127.0.0.1:1_000", "the port must be a whole number"),
    ("/dev/ttyUSB0,fast", "the baud rate must be a number in 1..10000000, got 'fast'"),
    ("serial://:57600", "expected a serial device before the baud rate"),
    ("serial:///dev/ttyS0", "expected serial://DEVICE:BAUD"),
    ("serial:/dev/x", "expected SCHEME:HOST:PORT"),
])
def test_refusals_say_what_is_expected(text, words):
    with pytest.raises(EndpointError, match="^" + words.replace(".", r"\.").replace("(", r"\(")):
        parse_endpoint(text)


def test_schemes_restrict_and_port_zero_is_asked_for():
    with pytest.raises(EndpointError, match="one of udp, udpin, tcpin "):
        parse_endpoint("tcp:h:1", ("udpin", "tcpin"))
    with pytest.raises(EndpointError, match="serial device"):
        parse_endpoint("udpbcast:h:1", MAVSDK_SCHEMES)
    assert parse_endpoint("udpin:h:0", port_zero=True).port == 0


def test_mavsdk_cannot_take_a_broadcast_or_a_serial_device_without_baud():
    with pytest.raises(EndpointError, match="MAVSDK has no udpbcast"):
        _ = Endpoint("udpbcast", "h", 1).mavsdk_url
    with pytest.raises(EndpointError, match="baud rate"):
        _ = parse_endpoint("/dev/ttyS0").mavsdk_url


# --- the callers ------------------------------------------------------------------------

def test_slalom_run_connect_gives_pymavlink_its_own_spelling(tmp_path):
    from companion.app.run import check_pymavlink_url

    assert check_pymavlink_url("udp:0.0.0.0:14550") == "udpin:0.0.0.0:14550"
    assert check_pymavlink_url("tcpout://127.0.0.1:5760") == "tcp:127.0.0.1:5760"
    assert check_pymavlink_url("/dev/null:57600") == "/dev/null,57600"  # pymavlink: DEV,BAUD
    device = tmp_path / "ttyFAKE"
    device.write_text("")
    assert check_pymavlink_url(f"serial://{device}:57600") == f"{device},57600"
    assert check_pymavlink_url("COM4") == "COM4"
    with pytest.raises(InputError, match=r"^--connect foo:bar: expected SCHEME:HOST:PORT"):
        check_pymavlink_url("foo:bar")
    with pytest.raises(InputError, match=r"no serial device /dev/nonexist$"):
        check_pymavlink_url("/dev/nonexist:57600")


def test_px4_link_urls():
    from companion.link.px4 import parse_url

    assert parse_url("udpin:127.0.0.1:14550").url == "udpin://127.0.0.1:14550"
    assert parse_url("/dev/ttyAMA0:921600").url == "serial:///dev/ttyAMA0:921600"
    for bad, words in [("udpbcast:1.2.3.255:14550", "expected SCHEME"),
                       ("/dev/ttyAMA0", "MAVSDK needs the baud rate"),
                       ("udpout://0.0.0.0:14540", "udpout needs the autopilot's address"),
                       ("udpin://0.0.0.0:0", "the port must be")]:
        with pytest.raises(LinkError, match=f"^bad PX4 connection URL '{bad}': {words}"):
            parse_url(bad)


def test_sitl_links_keep_kind_and_string():
    from sitl.net.server import LinkSpec, parse_link

    spec = parse_link("tcp:127.0.0.1:0")
    assert isinstance(spec, LinkSpec) and (spec.kind, spec.port) == ("tcp", 0)
    assert str(spec) == "tcp:127.0.0.1:0"
    assert parse_link("udp:127.0.0.1:14550") == LinkSpec("udpin", "127.0.0.1", 14550)
    assert parse_link("tcpin://127.0.0.1:5760").kind == "tcpin"
    for bad in ("serial:/dev/x", "/dev/ttyS0:57600", "udpbcast:h:1"):
        with pytest.raises(ValueError, match=r"^expected SCHEME:HOST:PORT"):
            parse_link(bad)

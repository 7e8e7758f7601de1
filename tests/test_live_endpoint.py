"""Endpoints: ``scheme://HOST[:PORT]`` arguments parsed or refused naming the option; loopback and
name resolution."""

import pytest

from coreach.exceptions import ConfigurationError
from coreach.live.endpoint import is_loopback, parse_endpoint, resolve


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("udp://127.0.0.1:9000", ("udp", "127.0.0.1", 9000)),
        ("natnet://localhost", ("natnet", "localhost", 1510)),
        ("udp://[::1]:5", ("udp", "::1", 5)),
    ],
)
def test_endpoints_parse(text, expected):
    e = parse_endpoint("--x", text, {"udp": None, "natnet": 1510})
    assert (e.scheme, e.host, e.port) == expected


@pytest.mark.parametrize(
    "text",
    [
        "127.0.0.1:9000",
        "tcp://h:1",
        "udp://h",
        "udp://h:0",
        "udp://h:70000",
        "udp://:80",
        "udp://h:x",
    ],
)
def test_bad_endpoints_are_refused_naming_the_option(text):
    with pytest.raises(ConfigurationError) as info:
        parse_endpoint("--robot", text, {"udp": None, "natnet": 1510})
    assert info.value.field == "--robot"


def test_loopback_hosts_are_recognised():
    assert is_loopback("localhost") and is_loopback("127.0.0.9") and is_loopback("::1")
    assert not is_loopback("10.0.0.1") and not is_loopback("example.invalid")


def test_resolve_gives_a_numeric_address_or_names_the_host():
    assert resolve(("127.0.0.1", 9)) == ("127.0.0.1", 9)
    with pytest.raises(ConfigurationError, match="host"):
        resolve(("no such host.invalid", 9))


def test_same_address_compares_host_and_port_of_tuples_and_lists():
    from coreach.live.endpoint import same_address

    assert same_address(("127.0.0.1", 15500), ["127.0.0.1", 15500])
    assert not same_address(("127.0.0.1", 15500), ("127.0.0.1", 15501))
    assert not same_address(("127.0.0.1", 15500), ("127.0.0.2", 15500))

"""Addresses of the live ports: ``scheme://HOST:PORT`` arguments, loopback test, name resolution.

The robot port (``--robot udp://HOST:PORT``) and the motion-capture source (``--mocap
natnet://HOST`` or ``udp://HOST:PORT``) are named by an :class:`Endpoint`; a receiving port
compares a datagram's sender with the peer's :func:`resolve`-d numeric address.
"""

from __future__ import annotations

import ipaddress
import socket
from collections.abc import Mapping
from dataclasses import dataclass

from coreach.exceptions import ConfigurationError

__all__ = ["Address", "Endpoint", "parse_endpoint", "is_loopback", "resolve", "same_address"]

Address = tuple[str, int]


@dataclass(frozen=True)
class Endpoint:
    """A parsed ``scheme://HOST:PORT`` argument.

    Attributes:
        scheme: ``udp`` or ``natnet``.
        host: Host name or IP address.
        port: UDP port.
    """

    scheme: str
    host: str
    port: int

    @property
    def address(self) -> Address:
        """``(host, port)`` for ``sendto``."""
        return (self.host, self.port)

    def __str__(self) -> str:
        return f"{self.scheme}://{self.host}:{self.port}"


def parse_endpoint(option: str, text: str, default_ports: Mapping[str, int | None]) -> Endpoint:
    """Parse ``scheme://HOST[:PORT]`` for an option.

    Args:
        option: The option's name, for the message (``--robot``).
        text: The argument.
        default_ports: Accepted schemes and their default port (None: the port is required).

    Raises:
        ConfigurationError: Unknown scheme, no host, a port outside [1, 65535] or missing.
    """
    schemes = "|".join(
        f"{s}://HOST" + ("[:PORT]" if p else ":PORT") for s, p in default_ports.items()
    )
    scheme, sep, rest = text.partition("://")
    if not sep or scheme not in default_ports:
        raise ConfigurationError(option, text, schemes)
    host, colon, port_text = rest.rpartition(":")
    if not colon:
        host, port_text = rest, ""
    if host.startswith("[") and host.endswith("]"):
        host = host[1:-1]
    if not host or "/" in host or " " in host:
        raise ConfigurationError(option, text, f"{schemes} with a host name or address")
    default = default_ports[scheme]
    if port_text == "":
        if default is None:
            raise ConfigurationError(option, text, f"{scheme}://HOST:PORT (the port is required)")
        port = default
    else:
        port = int(port_text) if port_text.isdigit() else -1
        if not 1 <= port <= 65535:
            raise ConfigurationError(option, text, f"{schemes} with a port in [1, 65535]")
    return Endpoint(scheme, host, port)


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and addresses in 127.0.0.0/8 or ::1."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def resolve(address: Address) -> Address:
    """``(host, port)`` with the host resolved to a numeric address (for comparing senders).

    Raises:
        ConfigurationError: The host name does not resolve.
    """
    try:
        info = socket.getaddrinfo(address[0], address[1], type=socket.SOCK_DGRAM)
    except (socket.gaierror, UnicodeError) as exc:
        raise ConfigurationError(
            "host", address[0], f"a resolvable host name or address ({exc})"
        ) from exc
    host = str(info[0][4][0])
    return (host, int(address[1]))


def same_address(a: Address, b: Address) -> bool:
    """Whether two (host, port) pairs are one sender (a datagram's ``recvfrom`` address against
    a peer's resolved one; a list or a tuple alike)."""
    return a[0] == b[0] and a[1] == b[1]

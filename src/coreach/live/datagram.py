"""Non-blocking UDP datagram I/O shared by the live ports: bind, drain, send; never raise.

Sockets are anything with ``sendto``, ``recvfrom`` (raising ``BlockingIOError`` when empty),
``getsockname`` and ``close`` (:class:`DatagramSocket`): a real non-blocking UDP socket, or a
test shim that drops, duplicates or reorders datagrams deterministically. A real socket also has
``recvfrom_into``, which a port's hot path uses to receive into a buffer it keeps.
"""

from __future__ import annotations

import logging
import socket
from typing import Protocol

from coreach.exceptions import ConfigurationError
from coreach.live.endpoint import Address

__all__ = ["DatagramSocket", "MAX_DATAGRAM", "MAX_DRAIN", "open_udp", "receive_pending", "send_datagram"]

_log = logging.getLogger(__name__)

MAX_DATAGRAM = 65535
"""The largest UDP payload [bytes]."""
MAX_DRAIN = 4096
"""Datagrams read per call at most: a flood on the port cannot hold a tick forever."""


class DatagramSocket(Protocol):
    """The part of a non-blocking UDP socket the endpoints use."""

    def sendto(self, data: bytes, address: Address, /) -> int: ...

    def recvfrom(self, bufsize: int, /) -> tuple[bytes, Address]: ...

    def getsockname(self) -> Address: ...

    def close(self) -> None: ...


def open_udp(host: str = "127.0.0.1", port: int = 0) -> socket.socket:
    """A non-blocking UDP socket bound to ``(host, port)`` (loopback, any free port by default).

    Raises:
        ConfigurationError: The address cannot be bound (in use, not local).
    """
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_DGRAM)
    try:
        sock.setblocking(False)
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise ConfigurationError(
            "bind", f"{host}:{port}", f"a free local UDP address ({exc.strerror})"
        ) from exc
    return sock


def receive_pending(sock: DatagramSocket) -> list[tuple[bytes, Address]]:
    """Every datagram waiting on the non-blocking ``sock`` (at most 4096), with its sender
    ``(host, port)``; never blocks, never raises."""
    out: list[tuple[bytes, Address]] = []
    for _ in range(MAX_DRAIN):
        try:
            data, sender = sock.recvfrom(MAX_DATAGRAM)
            out.append((data, (sender[0], sender[1])))
        except (BlockingIOError, InterruptedError):
            break
        except ConnectionRefusedError:
            # Linux reports an earlier datagram's ICMP "port unreachable" on the next call:
            # the peer is not (yet) listening, which staleness handles.
            continue
        except OSError as exc:
            _log.warning("receive failed: %s", exc)
            break
    return out


def send_datagram(sock: DatagramSocket, data: bytes, address: Address) -> bool:
    """Send one datagram; False (and a warning for an unexpected error) if it could not leave."""
    try:
        sock.sendto(data, address)
        return True
    except (BlockingIOError, InterruptedError, ConnectionRefusedError):
        return False
    except OSError as exc:
        _log.warning("send to %s failed: %s", address, exc)
        return False

"""The faults the virtual cell injects into its outgoing streams (``coreach virtual-cell --fault``).

:class:`Faults` is the configuration (datagram loss, duplication and latency jitter, a
motion-capture dropout, garbage datagrams, the server dying), :class:`Outbox` applies the
datagram faults to one outgoing stream, :class:`Garbage` sends the random datagrams. The dropout
and the kill act on the cell's task itself (:class:`coreach.live.virtual_cell.VirtualCell`).
"""

from __future__ import annotations

import heapq
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from coreach.exceptions import ConfigurationError
from coreach.live.transport import Address, open_udp

__all__ = ["Faults", "Garbage", "Outbox"]


@dataclass(frozen=True)
class Faults:
    """Faults the virtual cell injects (all off by default).

    Attributes:
        loss: Probability that an outgoing datagram (state or mocap frame) is lost.
        jitter_s: Each outgoing datagram is delayed by a uniform time in [0, jitter_s] [s]
            (datagrams overtake each other: reordering).
        duplicate: Probability that an outgoing datagram is sent twice.
        mocap_dropout: ``(start, length)`` [s] of task time without any motion-capture frame.
        garbage_hz: Random datagrams per second to each client's port (robot and mocap).
        kill_at_s: Task time [s] at which the server process dies (no goodbye packet).
    """

    loss: float = 0.0
    jitter_s: float = 0.0
    duplicate: float = 0.0
    mocap_dropout: tuple[float, float] | None = None
    garbage_hz: float = 0.0
    kill_at_s: float | None = None

    def __post_init__(self) -> None:
        for name in ("loss", "duplicate"):
            v = getattr(self, name)
            if not 0.0 <= v <= 1.0:
                raise ConfigurationError(f"fault.{name}", v, "a probability in [0, 1]")
        if not 0.0 <= self.jitter_s <= 1.0:
            raise ConfigurationError(
                "fault.jitter_ms", self.jitter_s * 1e3, "a delay in [0, 1000] ms"
            )
        if not 0.0 <= self.garbage_hz <= 20000.0:
            raise ConfigurationError("fault.garbage_hz", self.garbage_hz, "a rate in [0, 20000] Hz")
        if self.mocap_dropout is not None and not (
            self.mocap_dropout[0] >= 0 and self.mocap_dropout[1] > 0
        ):
            raise ConfigurationError(
                "fault.mocap_dropout", self.mocap_dropout, "START:LENGTH in seconds, LENGTH > 0"
            )
        if self.kill_at_s is not None and not self.kill_at_s >= 0:
            raise ConfigurationError("fault.kill_at", self.kill_at_s, "a task time >= 0 [s]")

    @classmethod
    def parse(cls, items: list[str]) -> Faults:
        """From ``--fault`` items: ``loss=0.05``, ``jitter_ms=3``, ``duplicate=0.01``,
        ``mocap_dropout=0.25:0.1``, ``garbage_hz=1000``, ``kill_at=0.3``.

        Raises:
            ConfigurationError: Unknown name or a bad value (field ``--fault``).
        """
        kw: dict[str, Any] = {}
        for item in items:
            name, eq, value = item.partition("=")
            try:
                if not eq:
                    raise ValueError(item)
                if name in ("loss", "duplicate", "garbage_hz"):
                    kw[name] = float(value)
                elif name == "jitter_ms":
                    kw["jitter_s"] = float(value) / 1e3
                elif name == "mocap_dropout":
                    start, _, length = value.partition(":")
                    kw["mocap_dropout"] = (float(start), float(length))
                elif name == "kill_at":
                    kw["kill_at_s"] = float(value)
                else:
                    raise KeyError(name)
            except (ValueError, KeyError) as exc:
                raise ConfigurationError(
                    "--fault",
                    item,
                    "NAME=VALUE with NAME one of loss, jitter_ms, duplicate, mocap_dropout (START:LENGTH), garbage_hz, kill_at",
                ) from exc
            if not all(math.isfinite(float(v)) for v in np.ravel(list(kw.values())[-1])):
                raise ConfigurationError("--fault", item, "a finite value")
        return cls(**kw)


class Outbox:
    """Outgoing datagrams through the fault model: loss, duplication and delay (seeded).

    Each datagram is an ``action`` (a callable that sends it). :meth:`send` drops it with
    probability ``faults.loss``, sends it twice with probability ``faults.duplicate``, and with
    ``faults.jitter_s`` holds each copy for a uniform delay in ``[0, jitter_s]`` [s] on ``now``'s
    clock; :meth:`flush` sends the held copies whose time has come, earliest first, so that a
    later datagram with a shorter delay overtakes an earlier one (reordering).
    """

    def __init__(self, faults: Faults, rng: np.random.Generator, now: Callable[[], float]) -> None:
        self.faults = faults
        self.rng = rng
        self.now = now
        self._queue: list[tuple[float, int, Callable[[], object]]] = []
        self._n = 0
        self.lost = 0
        self.duplicated = 0

    def send(self, action: Callable[[], object]) -> None:
        """Send (or lose, duplicate, hold) one datagram."""
        f = self.faults
        if f.loss and self.rng.random() < f.loss:
            self.lost += 1
            return
        copies = 2 if f.duplicate and self.rng.random() < f.duplicate else 1
        self.duplicated += copies - 1
        for _ in range(copies):
            if f.jitter_s:
                self._n += 1
                heapq.heappush(
                    self._queue, (self.now() + self.rng.uniform(0.0, f.jitter_s), self._n, action)
                )
            else:
                action()

    def flush(self) -> None:
        """Send every held datagram whose release time has come."""
        now = self.now()
        while self._queue and self._queue[0][0] <= now:
            heapq.heappop(self._queue)[2]()

    @property
    def next_due(self) -> float:
        """Release time [s] of the next delayed datagram (``inf`` if none)."""
        return self._queue[0][0] if self._queue else math.inf


class Garbage:
    """Random datagrams (``faults.garbage_hz``) to the clients' ports, from a socket of its own.

    Each control period due (at most one burst per ``1 / garbage_hz``) sends
    ``max(1, round(garbage_hz * dt))`` datagrams of 1-299 random bytes (seeded) to every target.

    Args:
        rate_hz: Datagrams per second to each target, > 0.
        dt: The control period [s].
        rng: The seeded generator of the bytes (the cell's, shared with its :class:`Outbox`).
    """

    def __init__(self, rate_hz: float, dt: float, rng: np.random.Generator) -> None:
        self.rate_hz = rate_hz
        self.dt = dt
        self.rng = rng
        self._sock = open_udp()
        self._next = -math.inf

    def reset(self) -> None:
        """Start a run: the first call of :meth:`send_due` sends."""
        self._next = -math.inf

    def send_due(self, wall: float, targets: list[Address]) -> None:
        """At clock time ``wall`` [s], send this period's datagrams if they are due."""
        if wall < self._next:
            return
        self._next = wall + 1.0 / self.rate_hz
        rng = self.rng
        for _ in range(max(1, int(round(self.rate_hz * self.dt)))):
            junk = rng.bytes(int(rng.integers(1, 300)))
            for target in targets:
                try:
                    self._sock.sendto(junk, target)
                except OSError:
                    pass

    def close(self) -> None:
        """Close the socket."""
        self._sock.close()

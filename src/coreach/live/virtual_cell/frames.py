"""The virtual cell's motion-capture streams: each delivered frame of the motion-capture model
out on NatNet and/or the plain pose stream, through the fault model (:class:`FrameStreamer`)."""

from __future__ import annotations

import array
from collections.abc import Callable
from typing import Any

from coreach.live.faults import Outbox
from coreach.live.natnet import MocapFrame, NatNetServer, RigidBodyPose
from coreach.live.pose_stream import PoseStreamServer

__all__ = ["FrameStreamer"]


class FrameStreamer:
    """Streams delivered motion-capture frames, stamped with their capture times on the clock.

    Args:
        natnet: The NatNet server, or None.
        pose_stream: The plain pose stream server, or None.
        body_id: Rigid body streaming ID of the object.
        rate_hz: The motion capture's frame rate [Hz] (the frame numbers).
        dropout: ``(start, length)`` [s] of task time in which no frame is sent (the injected
            dropout), or None.
        now: The clock of the stamps [s].
    """

    def __init__(
        self,
        natnet: NatNetServer | None,
        pose_stream: PoseStreamServer | None,
        body_id: int,
        rate_hz: float,
        dropout: tuple[float, float] | None,
        now: Callable[[], float],
    ) -> None:
        self.natnet = natnet
        self.pose_stream = pose_stream
        self.body_id = body_id
        self.rate_hz = rate_hz
        self.dropout = dropout
        self._now = now
        self.send_late = array.array("d")
        """How long after its delivery time each frame was sent [s] (before any injected
        jitter): the summary's ``mocap_send_late_us``."""

    def reset(self) -> None:
        """Start a run: no frame sent yet."""
        self.send_late = array.array("d")

    def stream(self, samples: list[Any], wall_start: float, outbox: Outbox) -> None:
        """Send ``samples`` (:class:`coreach.sim.mocap.MocapSample`, delivered now) through
        ``outbox``; ``wall_start`` [s] is the clock time of task time 0 (none in the dropout)."""
        d = self.dropout
        now = self._now()
        for sample in samples:
            if d is not None and d[0] <= sample.time < d[0] + d[1]:
                continue
            self.send_late.append(now - (wall_start + sample.delivered_at))
            self._send(outbox, sample, wall_start)

    def _send(self, outbox: Outbox, sample: Any, wall_start: float) -> None:
        stamp = wall_start + sample.time
        frame_number = int(round(sample.time * self.rate_hz))
        natnet, pose_stream = self.natnet, self.pose_stream
        if natnet is not None:
            frame = MocapFrame(
                frame_number,
                stamp,
                (RigidBodyPose(self.body_id, sample.position, sample.orientation),),
            )
            outbox.send(lambda: natnet.send_frame(frame))
        if pose_stream is not None:
            p, q = sample.position, sample.orientation
            outbox.send(
                lambda: pose_stream.send_pose(self.body_id, frame_number, stamp, p, q)
            )

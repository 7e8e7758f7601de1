"""The virtual cell's frame streamer: each delivered frame on both streams, stamped with its
capture time on the clock and numbered at the frame rate; none in the injected dropout; the
send lateness of each frame sent."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from coreach.live.faults import Faults, Outbox
from coreach.live.virtual_cell.frames import FrameStreamer


class Recorder:
    def __init__(self):
        self.frames, self.poses = [], []

    def send_frame(self, frame):
        self.frames.append(frame)

    def send_pose(self, body_id, frame_number, stamp, p, q):
        self.poses.append((body_id, frame_number, stamp, p, q))


def _sample(t, latency=0.004):
    return SimpleNamespace(
        time=t, position=np.array([t, 0.0, 1.0]), orientation=np.array([1.0, 0.0, 0.0, 0.0]),
        delivered_at=t + latency,
    )


def test_frames_go_to_both_streams_except_in_the_dropout():
    rec = Recorder()
    now = [100.02]
    streamer = FrameStreamer(rec, rec, 7, 240.0, (0.01, 0.005), lambda: now[0])
    outbox = Outbox(Faults(), np.random.default_rng(0), lambda: now[0])
    samples = [_sample(k / 240.0) for k in range(6)]
    streamer.stream(samples, 100.0, outbox)
    kept = [s for s in samples if not 0.01 <= s.time < 0.015]
    assert len(kept) == 5
    assert [f.frame_number for f in rec.frames] == [p[1] for p in rec.poses] == [0, 1, 2, 4, 5]
    for frame, pose, s in zip(rec.frames, rec.poses, kept, strict=True):
        assert frame.timestamp == pose[2] == pytest.approx(100.0 + s.time)
        assert frame.bodies[0].body_id == pose[0] == 7
        assert np.array_equal(frame.bodies[0].position, s.position)
    late = np.array(streamer.send_late)
    assert np.allclose(late, [now[0] - (100.0 + s.delivered_at) for s in kept])
    streamer.reset()
    assert len(streamer.send_late) == 0


def test_no_stream_no_send():
    streamer = FrameStreamer(None, None, 1, 240.0, None, lambda: 0.0)
    outbox = Outbox(Faults(), np.random.default_rng(0), lambda: 0.0)
    streamer.stream([_sample(0.0, latency=0.0)], 0.0, outbox)
    assert list(streamer.send_late) == [0.0]

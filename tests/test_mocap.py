"""Motion-capture model: rate, latency, noise level, dropouts, determinism."""

import numpy as np
import pytest

from coreach.exceptions import ConfigurationError
from coreach.sim.mocap import MocapConfig, MotionCapture


def _run(mc: MotionCapture, duration: float = 2.0, speed: float = 3.0):
    out = []
    for k in range(int(duration * 1000) + 1):
        t = k * 1e-3
        mc.observe(t, np.array([speed * t, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))
        out += mc.deliver(t)
    return out


def test_frames_at_240_hz_delivered_after_latency_with_1mm_noise():
    mc = MotionCapture(MocapConfig(dropout_probability=0.0), seed=0)
    samples = _run(mc)
    times = np.array([s.time for s in samples])
    assert np.allclose(np.diff(times), 1 / 240, atol=1e-9)
    delays = np.array([s.delivered_at - s.time for s in samples])
    assert np.allclose(delays, 0.004)
    # Frame times fall between physics steps: the true pose is interpolated, so only noise remains.
    err = np.array([s.position - [3.0 * s.time, 0.0, 1.0] for s in samples])
    assert err.std() == pytest.approx(0.001, rel=0.1)
    assert abs(err.mean()) < 2e-4


def test_occlusions_drop_frames_and_runs_are_reproducible():
    cfg = MocapConfig(dropout_probability=0.05, dropout_duration_s=(0.02, 0.05))
    a = _run(MotionCapture(cfg, seed=7))
    b = _run(MotionCapture(cfg, seed=7))
    c = _run(MotionCapture(cfg, seed=8))
    assert [s.time for s in a] == [s.time for s in b]
    assert np.array_equal(a[10].position, b[10].position)
    assert [s.time for s in a] != [s.time for s in c]
    gaps = np.diff([s.time for s in a])
    assert len(a) < 0.95 * 481 and gaps.max() >= 0.02


def test_bad_configuration_is_refused_naming_the_field():
    with pytest.raises(ConfigurationError, match="mocap.latency_s"):
        MocapConfig(latency_s=-0.001)
    with pytest.raises(ConfigurationError, match="mocap.dropout_duration_s"):
        MocapConfig(dropout_duration_s=(0.05, 0.01))


def test_the_simulated_source_delivers_the_model_frames_as_loop_samples():
    from coreach.loop import ObjectSource
    from coreach.sim.mocap import SimObjectSource

    cfg = MocapConfig(dropout_probability=0.0)
    src = SimObjectSource(MotionCapture(cfg, seed=3))
    ref = MotionCapture(cfg, seed=3)
    assert isinstance(src, ObjectSource)
    got, expected = [], []
    for k in range(501):
        t = k * 1e-3
        p, q = np.array([t, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0])
        src.observe(t, p, q)
        ref.observe(t, p, q)
        if k % 2 == 0:  # polled at 500 Hz
            got += src.poll(t)
            expected += ref.deliver(t)
    assert [s.time for s in got] == [s.time for s in expected]
    assert all(np.array_equal(a.position, b.position) and a.received_at == b.delivered_at for a, b in zip(got, expected))
    assert src.counters()["frames"] == len(got) == 120


def test_next_delivery_time_is_the_oldest_pending_frames():
    mc = MotionCapture(MocapConfig(dropout_probability=0.0), seed=0)
    assert mc.next_delivery_time == np.inf
    for k in range(11):  # physics to 10 ms: frames at 0, 1/240 and 2/240 s
        mc.observe(k * 1e-3, np.array([0.0, 0.0, 1.0]), np.array([1.0, 0.0, 0.0, 0.0]))
    assert mc.next_delivery_time == pytest.approx(0.004)
    assert [s.time for s in mc.deliver(0.004)] == [0.0]
    assert mc.next_delivery_time == pytest.approx(1 / 240 + 0.004)
    mc.deliver(1.0)
    assert mc.next_delivery_time == np.inf


def test_a_pose_as_free_joint_coordinates_gives_the_same_frames_as_apart():
    cfg = MocapConfig(dropout_probability=0.1)
    apart, joined = MotionCapture(cfg, seed=5), MotionCapture(cfg, seed=5)
    rng = np.random.default_rng(0)
    for k in range(301):
        t = k * 1e-3
        p = rng.normal(size=3)
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        apart.observe(t, p, q)
        joined.observe_pose(t, np.concatenate((p, q)))
    a, b = apart.deliver(1.0), joined.deliver(1.0)
    assert len(a) == len(b) > 20
    for x, y in zip(a, b):
        assert x.time == y.time and x.delivered_at == y.delivered_at
        assert np.array_equal(x.position, y.position) and np.array_equal(x.orientation, y.orientation)


def test_observing_only_the_steps_around_each_frame_gives_the_same_frames():
    """observe_pose returns the next frame's time: a caller that skips the steps before the last
    one before it gets the same frames as one that observes every step."""
    cfg = MocapConfig(dropout_probability=0.1)
    every, around = MotionCapture(cfg, seed=2), MotionCapture(cfg, seed=2)
    rng = np.random.default_rng(3)
    due, skipped, t = -np.inf, 0, 0.0
    for k in range(1001):
        t += 1e-3  # as a world steps its time
        pose = np.concatenate((rng.normal(size=3), rng.normal(size=4)))
        pose[3:] /= np.linalg.norm(pose[3:])
        assert every.observe_pose(t, pose) == every.next_frame_time
        if due > (t + 1e-3) + 1e-12:
            skipped += 1
            continue
        due = around.observe_pose(t, pose)
    a, b = every.deliver(2.0), around.deliver(2.0)
    assert skipped > 400 and len(a) == len(b) > 80
    for x, y in zip(a, b):
        assert x.time == y.time
        assert np.array_equal(x.position, y.position) and np.array_equal(x.orientation, y.orientation)


def test_a_sample_from_fields_is_the_constructors():
    """The per-frame constructor gives the dataclass's instance: equal fields, repr, frozen."""
    import dataclasses

    from coreach.sim.mocap import MocapSample

    p, q = np.array([1.0, 2.0, 3.0]), np.array([1.0, 0.0, 0.0, 0.0])
    built, fast = MocapSample(0.5, p, q, 0.504), MocapSample.from_fields(0.5, p, q, 0.504)
    assert type(fast) is MocapSample and repr(fast) == repr(built)
    assert all(getattr(fast, f.name) is getattr(built, f.name) for f in dataclasses.fields(built))
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.time = 0.0


def test_deliver_samples_are_the_delivered_frames_as_the_loops_samples() -> None:
    """deliver_samples gives the frames deliver gives (same times, poses to the bit, delivery
    time as received_at) as coreach.loop.ObjectSample, without a frame number."""
    from coreach.loop import ObjectSample

    cfg = MocapConfig(dropout_probability=0.05)
    a, b = MotionCapture(cfg, seed=5), MotionCapture(cfg, seed=5)
    got, expected = [], []
    for k in range(1001):
        t = k * 1e-3
        pose = np.array([t, 0.2 * t, 1.0, np.cos(t), np.sin(t), 0.0, 0.0])
        a.observe_pose(t, pose)
        b.observe_pose(t, pose)
        if k % 2 == 0:
            got += a.deliver_samples(t)
            expected += b.deliver(t)
    assert len(got) == len(expected) > 150
    for s, m in zip(got, expected):
        assert type(s) is ObjectSample and s.frame == -1
        assert s.time == m.time and s.received_at == m.delivered_at
        assert np.array_equal(s.position, m.position) and np.array_equal(s.orientation, m.orientation)

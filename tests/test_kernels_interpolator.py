"""The interpolator's kernels against their numpy twins (the expressions they replaced in
``JointInterpolator``), bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.kernels import interp_delayed_point, interp_pass_through
from coreach.kernels.interpolator import interp_catch_up

SHAPE = (2, 7)


def pass_through_twin(q_c, qd_c, age, q_r, step_tol, speed):
    q_t = q_c + qd_c * age if age > 0.0 else q_c
    ok = bool(np.all(np.abs(q_t - q_r) <= step_tol) and np.all(np.abs(qd_c) <= speed))
    return ok, np.array(q_t, dtype=np.float64), np.array(qd_c, dtype=np.float64)


def delayed_point_twin(q_c, qd_c, age, q_r, qd_r, catch_up, closing, ref_cap, speed, dt, ext):
    cap = np.minimum(np.maximum(ref_cap, np.abs(qd_c)), speed)
    reach = np.maximum(np.maximum(catch_up, np.abs(qd_c)), np.abs(qd_r))
    bound = np.minimum(reach + closing, cap) * dt
    moving = np.abs(qd_c) > 1e-12
    safe = np.where(moving, qd_c, 1.0)
    t1 = (q_r - bound - q_c) / safe
    t2 = (q_r + bound - q_c) / safe
    lo, hi = np.minimum(t1, t2), np.maximum(t1, t2)
    tau = np.where(moving, np.minimum(hi, age), age)
    found = np.where(moving, tau >= np.maximum(lo, -ext) - 1e-12, np.abs(q_c - q_r) <= bound)
    found &= np.abs(qd_c) <= speed
    q_d = np.where(found, np.clip(q_c + qd_c * tau, q_r - bound, q_r + bound), q_r)
    qd_d = np.where(found, np.broadcast_to(qd_c, q_r.shape), qd_r)
    lag = float(np.max(age - tau[found])) if found.any() else 0.0
    return q_d, qd_d, found, lag


def _limits(rng):
    speed = rng.uniform(1.0, 3.0, SHAPE)
    return speed, speed * 0.8, speed * 0.1, np.minimum(speed, speed * 0.9)


@pytest.mark.parametrize("seed", range(40))
def test_pass_through_equals_its_twin_to_the_bit(seed):
    rng = np.random.default_rng(seed)
    speed, *_ = _limits(rng)
    dt = 0.002
    step_tol = speed * dt * (1.0 + 1e-9)
    q_r = rng.uniform(-2.0, 2.0, SHAPE)
    # Near the reference (mostly passing), sometimes a joint beyond a step or its speed limit.
    qd_c = rng.uniform(-1.0, 1.0, SHAPE) * speed * rng.choice([0.8, 1.0, 1.2])
    age = float(rng.choice([0.0, 0.0, 0.002, 0.004, 0.01]))
    q_c = q_r - qd_c * age + rng.normal(0.0, 1.0, SHAPE) * speed * dt * rng.choice([0.1, 0.5, 2.0])
    ok, q_t, qd_t = pass_through_twin(q_c, qd_c, age, q_r, step_tol, speed)
    q_out, qd_out = np.empty(SHAPE), np.empty(SHAPE)
    assert interp_pass_through(q_c, qd_c, age, q_r, step_tol, speed, q_out, qd_out) is ok
    if ok:
        assert np.array_equal(q_out, q_t) and np.array_equal(qd_out, qd_t)


def test_pass_through_refuses_a_step_beyond_the_tolerance_and_a_speed_beyond_the_limit():
    speed = np.full(SHAPE, 2.0)
    tol = speed * 0.002
    z = np.zeros(SHAPE)
    out = (np.empty(SHAPE), np.empty(SHAPE))
    assert interp_pass_through(z, z, 0.0, z, tol, speed, *out)
    q = z.copy()
    q[1, 3] = 0.0041
    assert not interp_pass_through(q, z, 0.0, z, tol, speed, *out)
    qd = z.copy()
    qd[0, 0] = 2.01
    assert not interp_pass_through(z, qd, 0.0, z, tol, speed, *out)


@pytest.mark.parametrize("seed", range(60))
def test_delayed_point_equals_its_twin_to_the_bit(seed):
    rng = np.random.default_rng(1000 + seed)
    speed, catch_up, closing, ref_cap = _limits(rng)
    dt, ext = 0.002, 0.01
    q_r = rng.uniform(-2.0, 2.0, SHAPE)
    qd_r = rng.uniform(-0.9, 0.9, SHAPE) * speed
    qd_c = rng.uniform(-1.0, 1.0, SHAPE) * speed * rng.choice([0.8, 1.0, 1.1])
    qd_c[rng.uniform(size=SHAPE) < 0.2] = 0.0  # resting joints
    age = float(rng.choice([0.0, 0.002, 0.003, 0.01]))
    # The reference a little behind the trajectory, or far from it.
    q_c = q_r - qd_c * rng.uniform(0.0, 0.012, SHAPE) + rng.normal(0.0, 1.0, SHAPE) * dt * rng.choice([0.01, 0.5, 5.0])
    want = delayed_point_twin(q_c, qd_c, age, q_r, qd_r, catch_up, closing, ref_cap, speed, dt, ext)
    q_d, qd_d, found = np.empty(SHAPE), np.empty(SHAPE), np.empty(SHAPE, dtype=np.bool_)
    lag = interp_delayed_point(
        q_c, qd_c, age, q_r, qd_r, catch_up, closing, ref_cap, speed, dt, ext, q_d, qd_d, found
    )
    assert np.array_equal(found, want[2])
    assert np.array_equal(q_d, want[0]) and np.array_equal(qd_d, want[1])
    assert lag == want[3]


def test_delayed_point_finds_none_far_from_the_trajectory_and_keeps_the_reference():
    speed = np.full(SHAPE, 2.0)
    q_r = np.zeros(SHAPE)
    qd_r = np.full(SHAPE, 0.5)
    q_c = np.full(SHAPE, 1.0)  # 1 rad away: beyond any period's reach
    qd_c = np.full(SHAPE, 1.0)
    q_d, qd_d, found = np.empty(SHAPE), np.empty(SHAPE), np.empty(SHAPE, dtype=np.bool_)
    lag = interp_delayed_point(
        q_c, qd_c, 0.002, q_r, qd_r, 0.8 * speed, 0.1 * speed, 0.9 * speed, speed, 0.002, 0.01,
        q_d, qd_d, found,
    )
    assert not found.any() and lag == 0.0
    assert np.array_equal(q_d, q_r) and np.array_equal(qd_d, qd_r)


def catch_up_twin(
    q_c, qd_c, age, q_r, qd_r, speed, catch_up, closing, ref_cap, a, qd_target, target_moving,
    follow, dt, ext, on_path, q_d, qd_d,
):
    """The numpy catch-up path JointInterpolator.update ran before interp_catch_up."""
    q_t = q_c + qd_c * age if age > 0.0 else q_c
    qd_t = np.clip(qd_c, -speed, speed)
    e = q_t - q_r
    mag = np.abs(e)
    cap = np.maximum(catch_up, np.abs(qd_t))
    if follow:
        v = np.clip(e / dt, qd_t - closing, qd_t + closing)
        v = np.clip(v, -(cap + closing), cap + closing)
        near = (mag <= speed * ext) & target_moving
        base = qd_r + np.where(near, qd_t - qd_target, 0.0)
        qd_new = np.clip(v, base - a * dt, base + a * dt)
    else:
        cap = np.minimum(cap, np.sqrt(2.0 * a * mag))
        v = np.sign(e) * np.minimum(cap, mag / dt)
        qd_new = np.clip(v, qd_r - a * dt, qd_r + a * dt)
    lim = np.minimum(np.maximum(ref_cap, np.abs(qd_t)), speed)
    np.clip(qd_new, -lim, lim, out=qd_new)
    q_new = q_r + qd_new * dt
    q_new = np.where(on_path, q_d, q_new)
    qd_new = np.where(on_path, qd_d, qd_new)
    return q_new, qd_new, qd_t


@pytest.mark.parametrize("seed", range(60))
def test_catch_up_equals_its_twin_to_the_bit(seed):
    rng = np.random.default_rng(2000 + seed)
    speed, catch_up, closing, ref_cap = _limits(rng)
    a = speed / 0.2
    dt, ext = 0.002, 0.01
    q_r = rng.uniform(-2.0, 2.0, SHAPE)
    qd_r = rng.uniform(-0.9, 0.9, SHAPE) * speed
    qd_c = rng.uniform(-1.0, 1.0, SHAPE) * speed * rng.choice([0.8, 1.0, 1.2])
    qd_c[rng.uniform(size=SHAPE) < 0.2] = 0.0  # resting joints
    age = float(rng.choice([0.0, 0.002, 0.01]))
    # A jump, a small lag, or the reference on the target (e = 0 exactly).
    q_c = q_r + rng.normal(0.0, 1.0, SHAPE) * rng.choice([1e-4, 0.01, 0.5])
    if age == 0.0:
        exact = rng.uniform(size=SHAPE) < 0.2
        q_c[exact] = q_r[exact]
    qd_target = rng.uniform(-1.0, 1.0, SHAPE) * speed
    target_moving, follow = bool(rng.integers(2)), bool(rng.integers(2))
    on_path = rng.uniform(size=SHAPE) < rng.choice([0.0, 0.3])
    q_d, qd_d = rng.uniform(-2.0, 2.0, SHAPE), rng.uniform(-1.0, 1.0, SHAPE)
    args = (q_c, qd_c, age, q_r, qd_r, speed, catch_up, closing, ref_cap, a, qd_target,
            target_moving, follow, dt, ext, on_path, q_d, qd_d)
    want = catch_up_twin(*args)
    out = (np.empty(SHAPE), np.empty(SHAPE), np.empty(SHAPE))
    interp_catch_up(*args, *out)
    for got, expected in zip(out, want, strict=True):
        assert np.array_equal(got.view(np.int64), expected.view(np.int64))


def test_catch_up_towards_a_resting_target_brakes_within_the_acceleration_and_stops_there():
    speed = np.full(SHAPE, 2.0)
    a = speed / 0.2
    dt = 0.002
    q, qd = np.zeros(SHAPE), np.full(SHAPE, 1.6)  # moving at 0.8 of the limit
    target = np.full(SHAPE, 0.3)
    none = np.zeros(SHAPE, dtype=np.bool_)
    for _ in range(400):
        q_new, qd_new, qd_t = np.empty(SHAPE), np.empty(SHAPE), np.empty(SHAPE)
        interp_catch_up(
            target, np.zeros(SHAPE), 0.0, q, qd, speed, 0.8 * speed, 0.1 * speed, 0.9 * speed, a,
            np.zeros(SHAPE), False, False, dt, 0.01, none, q, qd, q_new, qd_new, qd_t,
        )
        assert np.all(np.abs(qd_new - qd) <= a * dt * (1.0 + 1e-12))
        assert np.all(np.abs(qd_new) <= 0.9 * speed)
        q, qd = q_new, qd_new
    assert np.allclose(q, target, atol=1e-9) and np.allclose(qd, 0.0, atol=1e-9)

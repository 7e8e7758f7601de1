"""The interpolator's kernels against their numpy twins (the expressions they replaced in
``JointInterpolator``), bit for bit."""

from __future__ import annotations

import numpy as np
import pytest

from coreach.kernels import interp_delayed_point, interp_pass_through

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

"""The planner tick's kernels (coreach.kernels.ds) against pure-numpy reference twins written here, to round-off."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coreach import kernels
from coreach.ds import rows
from coreach.ds.lpv import spring_damper_matrix
from coreach.ds.symmetry import remove_twist
from coreach.ds.virtual_object import embed
from coreach.so3 import (
    quat_exp, quat_from_axis_angle, quat_log, quat_multiply, quat_normalize, quat_rotate, quat_to_matrix,
)

RNG_SEEDS = range(8)


def _unit(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    return quat_normalize(rng.normal(size=(4,) if n is None else (n, 4)))


def _chart(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Twin of kernels.quat_chart: 2 sgn(w) vec(a conj(b))."""
    e = quat_multiply(a, b * [1.0, -1.0, -1.0, -1.0])
    return np.where(e[..., :1] >= 0.0, 2.0, -2.0) * e[..., 1:]


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_quaternion_helpers_equal_so3(seed: int) -> None:
    rng = np.random.default_rng(seed)
    a, b = _unit(rng), _unit(rng)
    r = rng.normal(size=3) * [1e-4, 0.5, 3.0][seed % 3]
    v = rng.normal(size=3)
    assert np.allclose(kernels.quat_multiply(*a, *b), quat_multiply(a, b), atol=1e-15)
    assert np.allclose(kernels.quat_exp(*r), quat_exp(r), atol=1e-15)
    assert np.allclose(kernels.quat_log(*a), quat_log(a), atol=1e-12)
    assert np.allclose(kernels.quat_rotate(*a, *v), quat_rotate(a, v), atol=1e-14)
    assert np.allclose(kernels.quat_chart(*a, *b), _chart(a, b), atol=1e-15)


def _input_fault_twin(obj: np.ndarray, arms: np.ndarray, bound: float) -> int:
    values = np.concatenate((obj, arms.ravel()))
    if not (np.isfinite(values).all() and np.abs(values).max() <= bound):
        return kernels.INPUT_BAD_VALUE
    if obj[3:7] @ obj[3:7] < 1e-18:
        return arms.shape[0]
    small = np.flatnonzero(np.einsum("ji,ji->j", arms[:, 12:16], arms[:, 12:16]) < 1e-18)
    return int(small[0]) if small.size else kernels.INPUT_OK


@pytest.mark.parametrize("fault", ["none", "nan", "inf", "large", "object_q", "arm_q"])
def test_input_fault_equals_twin(fault: str) -> None:
    rng = np.random.default_rng(1)
    obj, arms = rng.normal(size=19), rng.normal(size=(3, 16))
    if fault == "nan":
        arms[2, 7] = np.nan
    elif fault == "inf":
        obj[5] = -np.inf
    elif fault == "large":
        arms[0, 1] = 2e6
    elif fault == "object_q":
        obj[3:7] = 0.0
    elif fault == "arm_q":
        arms[1, 12:16] = 1e-10
    expected = _input_fault_twin(obj, arms, 1e6)
    assert kernels.input_fault(obj, arms, 1e6) == expected
    assert (expected == kernels.INPUT_OK) == (fault == "none")


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_gamma_kernels_equal_eq8(seed: int) -> None:
    rng = np.random.default_rng(seed)
    g, rate, eps, d, dd, dt = rng.uniform(0, 1), rng.uniform(0, 3), 0.05, rng.uniform(0, 2), rng.normal(), 0.002
    gd = rate * (1 - g) / (d + eps)
    gdd = -rate / (d + eps) * (gd + (1 - g) * dd / (d + eps))
    assert np.allclose(kernels.gamma_rates(g, rate, eps, d, dd), (gd, gdd), rtol=1e-14)
    assert math.isclose(kernels.gamma_advance(g, rate, eps, d, dt), 1 - (1 - g) * np.exp(-rate * dt / (d + eps)), rel_tol=1e-14)


def _frame_twin(chain: np.ndarray, target: np.ndarray, tau: float, dt: float) -> tuple[np.ndarray, np.ndarray, bool]:
    """The three lags as one matrix product on the stacked stages."""
    a = 1.0 - np.exp(-dt / tau)
    goal = np.r_[target[:3], 0.0, 0.0, 0.0]
    inputs = np.vstack((goal, chain[:2]))
    c = chain + (inputs - chain) * a
    values = np.concatenate((
        c[2, :3], (c[1, :3] - c[2, :3]) / tau, (c[0, :3] - 2 * c[1, :3] + c[2, :3]) / tau**2,
        quat_multiply(quat_exp(c[2, 3:]), target[3:]),
        (c[1, 3:] - c[2, 3:]) / tau, (c[0, 3:] - 2 * c[1, 3:] + c[2, 3:]) / tau**2,
    ))
    if np.abs(c - goal).max() < 1e-9:
        c = np.tile(goal, (3, 1))
        values = np.zeros(19)
        values[:3], values[9:13] = target[:3], target[3:]
        return c, values, True
    return c, values, False


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_frame_advance_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    target = np.r_[rng.normal(size=3), _unit(rng)]
    chain = np.c_[target[:3] + rng.normal(size=(3, 3)) * 0.1, rng.normal(size=(3, 3)) * 0.1]
    if seed == 0:  # a chain within 1e-9 of its target settles onto it
        chain = np.c_[np.tile(target[:3], (3, 1)), np.zeros((3, 3))] + 1e-12
    ref_chain, ref_values, ref_settled = _frame_twin(chain.copy(), target, 0.02, 0.003)
    values = np.zeros(19)
    settled = kernels.frame_advance(chain, target, 0.02, 0.003, values)
    assert settled == ref_settled == (seed == 0)
    assert np.allclose(chain, ref_chain, atol=1e-15) and np.allclose(values, ref_values, atol=1e-12)


def _attractor_twin(obj, frame, centroid, g, rate, eps, max_speed=math.inf):  # type: ignore[no-untyped-def]
    q = obj[3:7] / np.linalg.norm(obj[3:7])
    w, al = obj[13:16], obj[16:19]
    o = quat_rotate(q, centroid)
    p = obj[0:3] + o
    v = obj[7:10] + np.cross(w, o)
    acc = obj[10:13] + np.cross(al, o) + np.cross(w, np.cross(w, o))
    xi = p - frame[0:3]
    d = np.linalg.norm(xi)
    gd, gdd = kernels.gamma_rates(g, rate, eps, d, xi @ v / d)
    q_i = frame[9:13]
    lg = quat_log(quat_multiply(q, q_i * [1, -1, -1, -1]))
    # S = xi - (1 - alpha) P xi, P = v v^T / |v|^2, alpha = max_speed / |v| above max_speed;
    # rates by the product rule on (1 - alpha) P with zero jerk.
    speed = np.linalg.norm(v)
    s, sv, sa = xi, v, acc
    if speed > max_speed:
        vv, va, aa = v @ v, v @ acc, acc @ acc
        P = np.outer(v, v) / vv
        P_d = (np.outer(acc, v) + np.outer(v, acc)) / vv - 2 * va * np.outer(v, v) / vv**2
        P_dd = (2 * np.outer(acc, acc) - 4 * va * (np.outer(acc, v) + np.outer(v, acc)) / vv
                - 2 * aa * np.outer(v, v) / vv + 8 * va**2 * np.outer(v, v) / vv**2) / vv
        c = 1 - max_speed / speed  # (1 - alpha) and its rates
        c_d = max_speed * va / speed**3
        c_dd = max_speed * (aa / speed**3 - 3 * va**2 / speed**5)
        M, M_d, M_dd = c * P, c_d * P + c * P_d, c_dd * P + 2 * c_d * P_d + c * P_dd
        s = xi - M @ xi
        sv = v - M_d @ xi - M @ v
        sa = acc - M_dd @ xi - 2 * M_d @ v - M @ acc
    tv, tw = g * sv + gd * s, g * w + gd * lg
    target = np.concatenate((frame[0:3] + g * s, np.zeros(3), tv, tw, tv, tw,
                             g * sa + 2 * gd * sv + gdd * s, g * al + 2 * gd * w + gdd * lg))
    return target, quat_multiply(quat_exp(g * lg), q_i), (d, gd, gdd)


@pytest.mark.parametrize("seed", RNG_SEEDS)
@pytest.mark.parametrize("max_speed", [math.inf, 0.7])
def test_attractor_equals_twin(seed: int, max_speed: float) -> None:
    rng = np.random.default_rng(seed)
    obj = rng.normal(size=19)
    obj[3:7] *= 1.7  # not a unit quaternion: the kernel normalises
    frame = rng.normal(size=19)
    frame[9:13] = _unit(rng)
    centroid = np.zeros(3) if seed % 2 else rng.normal(size=3) * 0.2
    g = rng.uniform(0, 1)
    ref_target, ref_q, ref_rates = _attractor_twin(obj, frame, centroid, g, 1.3, 0.05, max_speed)
    target, q_target = np.zeros(24), np.zeros(4)
    rates = kernels.attractor(obj, frame, centroid, g, 1.3, 0.05, max_speed, target, q_target)
    assert np.allclose(rates, ref_rates, rtol=1e-12)
    assert np.allclose(target, ref_target, rtol=1e-12, atol=1e-13)
    assert np.allclose(q_target, ref_q, atol=1e-14)


def _vo_case(seed: int, n: int):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    dt, c = 0.002, 1.0 / (n + 1)
    A_V = embed(spring_damper_matrix(100.0, 20.0), spring_damper_matrix(150.0, 24.0))
    A_R = np.stack([embed(spring_damper_matrix(400.0 + j, 40.0), spring_damper_matrix(300.0, 35.0)) for j in range(n)])
    S = np.linalg.inv(np.eye(12) - dt * A_V) * dt
    step = S @ np.hstack((c / dt * np.eye(12), A_V, np.eye(12) - dt * A_V, -c / dt * np.tile(np.eye(12), (1, n))))
    G = np.linalg.inv(np.eye(12) - dt * A_R)
    r = rng.normal(size=(n, 3)) * 0.3
    r -= r.mean(axis=0)
    arms = rng.normal(size=(n, 16))
    arms[:, 12:16] *= 1.3  # measured orientations need not be unit
    state = dict(
        x=np.r_[rng.normal(size=3), 0.0, 0.0, 0.0, rng.normal(size=6)], q=_unit(rng),
        deviation=rng.normal(size=12), virtual_states=rng.normal(size=(n, 12)),
        virtual_orientations=_unit(rng, n),
    )
    inputs = dict(dt=dt, step=step, G=G, r=r, q_obj=_unit(rng, n), arms=arms, target=rng.normal(size=24), q_target=_unit(rng))
    return inputs, state


def _vo_twin(i, s, fresh):  # type: ignore[no-untyped-def]
    """Eq. (1')-(3) with whole-array numpy, as the implicit step reads."""
    arms = i["arms"]
    q_arm = arms[:, 12:16] / np.linalg.norm(arms[:, 12:16], axis=1, keepdims=True)
    e = s["virtual_states"] - arms[:, :12]
    e[:, 3:6] = _chart(s["virtual_orientations"], q_arm)
    w = e.sum(axis=0) if fresh else s["deviation"]
    E = s["x"] - i["target"][:12]
    E[3:6] = _chart(s["q"], i["q_target"])
    d = i["step"] @ np.concatenate((w, E, i["target"][12:], e.ravel()))
    finite = bool(np.isfinite(d).all())
    x = s["x"] + d
    x[3:6] = 0.0
    q = quat_normalize(quat_multiply(quat_exp(d[3:6]), s["q"]))
    off = i["r"] @ quat_to_matrix(q).T
    xv = np.zeros_like(e)
    xv[:, 0:3] = x[0:3] + off
    xv[:, 6:9] = x[6:9] + np.cross(x[9:12], off)
    xv[:, 9:12] = x[9:12]
    ge = np.einsum("jab,jb->ja", i["G"], e)
    cmd = xv - ge
    q_cmd = quat_multiply(quat_exp(cmd[:, 9:12] * i["dt"]), q_arm)
    return finite, dict(x=x, q=q, deviation=ge.sum(axis=0), virtual_states=xv,
                        virtual_orientations=quat_multiply(q, i["q_obj"]), commands=cmd, command_orientations=q_cmd)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_vo_step_equals_twin(seed: int) -> None:
    n, fresh = 1 + seed % 4, seed % 3 == 0
    i, s = _vo_case(seed, n)
    ref_finite, ref = _vo_twin(i, {k: v.copy() for k, v in s.items()}, fresh)
    got = dict(s, commands=np.zeros((n, 12)), command_orientations=np.zeros((n, 4)))
    finite = kernels.vo_step(
        i["dt"], i["step"], i["G"], i["r"], i["q_obj"], i["arms"], i["target"], i["q_target"],
        got["x"], got["q"], got["deviation"], fresh, got["virtual_states"], got["virtual_orientations"],
        got["commands"], got["command_orientations"],
    )
    assert finite and ref_finite
    for key, value in ref.items():
        assert np.allclose(got[key], value, rtol=1e-12, atol=1e-12), key


def test_vo_step_reports_a_non_finite_increment() -> None:
    i, s = _vo_case(0, 2)
    i["target"][1] = np.inf
    s = dict(s, commands=np.zeros((2, 12)), command_orientations=np.zeros((2, 4)))
    assert not kernels.vo_step(
        i["dt"], i["step"], i["G"], i["r"], i["q_obj"], i["arms"], i["target"], i["q_target"], s["x"], s["q"],
        s["deviation"], False, s["virtual_states"], s["virtual_orientations"], s["commands"], s["command_orientations"],
    )


# --------------------------------------------------------------------------- grasp symmetry
def _remove_twist_twin(arms: np.ndarray, q_virtual: np.ndarray, virtual_states: np.ndarray, axes: np.ndarray) -> np.ndarray:
    """The rows the planner fed the VO before the kernel: ds.symmetry.remove_twist (numpy) on
    the normalised measured orientations, every other column copied."""
    out = arms.copy()
    q = arms[:, 12:16] / np.linalg.norm(arms[:, 12:16], axis=1, keepdims=True)
    out[:, 12:16], out[:, 9:12] = remove_twist(q, arms[:, 9:12], q_virtual, virtual_states[:, 9:12], axes)
    return out


def _twist_inputs(rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    arms = rng.normal(size=(n, 16))
    arms[:, 12:16] = _unit(rng, n) * rng.uniform(0.5, 2.0, size=(n, 1))  # not unit: normalised inside
    axes = rng.normal(size=(n, 3))
    return arms, _unit(rng, n), rng.normal(size=(n, 12)), axes / np.linalg.norm(axes, axis=1, keepdims=True)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_remove_twist_rows_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    arms, q_virtual, states, axes = _twist_inputs(rng, 1 + seed % 4)
    if seed % 2:
        # Arm 0 a half turn across its axis from its virtual point: no twist defined, kept.
        perp = np.cross(axes[0], rng.normal(size=3))
        arms[0, 12:16] = 1.3 * quat_multiply(q_virtual[0], quat_from_axis_angle(perp / np.linalg.norm(perp), np.pi))
    out = np.full_like(arms, np.nan)
    kernels.remove_twist_rows(arms, q_virtual, states, axes, out)
    ref = _remove_twist_twin(arms, q_virtual, states, axes)
    assert np.allclose(out, ref, rtol=0.0, atol=1e-14)
    # Only the orientation and the angular velocity change.
    assert np.array_equal(out[:, :9], arms[:, :9])
    if seed % 2:
        np.testing.assert_allclose(out[0, 12:16], arms[0, 12:16] / 1.3, atol=1e-14)


quaternion = st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4).filter(lambda v: np.linalg.norm(v) > 0.1)
direction = st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3).filter(lambda v: np.linalg.norm(v) > 0.1)
rate = st.lists(st.floats(-20.0, 20.0), min_size=3, max_size=3)


@settings(max_examples=80, deadline=None)
@given(quaternion, quaternion, direction, rate, rate, st.sampled_from(["any", "half_turn", "twist_only"]), st.floats(-3.0, 3.0))
def test_remove_twist_rows_equals_twin_for_any_orientations(q_arm, q_v, axis, w_arm, w_v, case, angle) -> None:  # type: ignore[no-untyped-def]
    a = np.asarray(axis) / np.linalg.norm(axis)
    q_v = quat_normalize(np.asarray(q_v))
    q_arm = np.asarray(q_arm)
    if case != "any":
        # A turn of the hand from its virtual point about the axis (a pure twist), or a half turn
        # about a direction across it (the twist is undefined: the hand is kept).
        perp = np.cross(a, [1.0, 0.0, 0.0]) if abs(a[0]) < 0.9 else np.cross(a, [0.0, 1.0, 0.0])
        turn = quat_from_axis_angle(a, angle) if case == "twist_only" else quat_from_axis_angle(perp / np.linalg.norm(perp), np.pi)
        q_arm = quat_multiply(q_v, turn)
    arms = np.zeros((1, 16))
    arms[0, 9:12], arms[0, 12:16] = w_arm, q_arm
    states = np.zeros((1, 12))
    states[0, 9:12] = w_v
    out = np.empty((1, 16))
    kernels.remove_twist_rows(arms, q_v[None], states, a[None], out)
    ref = _remove_twist_twin(arms, q_v[None], states, a[None])
    assert np.all(np.isfinite(out))
    assert np.allclose(out, ref, rtol=0.0, atol=1e-12)
    if case == "twist_only":
        assert abs(abs(out[0, 12:16] @ q_v) - 1.0) < 1e-12  # back on the virtual point
    elif case == "half_turn":
        np.testing.assert_allclose(out[0, 12:16], q_arm / np.linalg.norm(q_arm), atol=1e-12)


def _limit_twin(cmd, q_out, arms, dt, lin, ang):  # type: ignore[no-untyped-def]
    """The former ``Planner._limit`` (a Python loop over arms), on ``cmd`` and ``q_out`` in place;
    ``None``: no bound. True if any speed was scaled."""
    limited = False
    for j, (vx, vy, vz, wx, wy, wz) in enumerate(cmd[:, 6:12].tolist()):
        if lin is not None:
            speed = math.sqrt(vx * vx + vy * vy + vz * vz)
            if speed > lin:
                f = lin / speed
                vx, vy, vz = vx * f, vy * f, vz * f
                px, py, pz = arms[j, 0:3].tolist()
                cmd[j, 0:3] = (px + dt * vx, py + dt * vy, pz + dt * vz)
                cmd[j, 6:9] = (vx, vy, vz)
                limited = True
        if ang is not None:
            speed = math.sqrt(wx * wx + wy * wy + wz * wz)
            if speed > ang:
                f = ang / speed
                w = np.array((wx * f, wy * f, wz * f))
                cmd[j, 9:12] = w
                q_now = arms[j, 12:16] / np.linalg.norm(arms[j, 12:16])
                q_out[j] = quat_multiply(quat_exp(dt * w), q_now)
                limited = True
    return limited


def _limit_both(cmd, q_out, arms, dt, lin, ang):  # type: ignore[no-untyped-def]
    """The kernel's and the twin's results on copies: (cmd, q_out, limited) each."""
    k_cmd, k_q = cmd.copy(), q_out.copy()
    limited = kernels.limit_speeds(
        k_cmd, k_q, arms, dt, math.inf if lin is None else lin, math.inf if ang is None else ang
    )
    t_cmd, t_q = cmd.copy(), q_out.copy()
    return (k_cmd, k_q, limited), (t_cmd, t_q, _limit_twin(t_cmd, t_q, arms, dt, lin, ang))


def _limit_case(rng: np.random.Generator, n: int, lin: float, ang: float, case: str):  # type: ignore[no-untyped-def]
    cmd = rng.normal(size=(n, 12))
    arms = rng.normal(size=(n, 16))
    arms[:, 12:16] *= rng.uniform(0.5, 2.0, size=(n, 1))  # measured quaternions not normalised
    q_out = _unit(rng, n)
    v_dir = rng.normal(size=(n, 3))
    w_dir = rng.normal(size=(n, 3))
    v_dir /= np.linalg.norm(v_dir, axis=1, keepdims=True)
    w_dir /= np.linalg.norm(w_dir, axis=1, keepdims=True)
    scale = {"below": 0.5, "far_above": 1e4, "just_above": 1.0 + 1e-12}.get(case)
    if case == "zero":
        cmd[:, 6:12] = 0.0
    elif case == "at":
        # Exactly at the bound (an axis-aligned rate: its norm is the bound to the last bit).
        cmd[:, 6:12] = 0.0
        cmd[:, 6], cmd[:, 11] = lin, -ang
    elif case == "mixed":
        # One arm each: zero, below, at, above (rows cycle).
        for j in range(n):
            k = j % 4
            v = [0.0, 0.3 * lin, lin, 7.0 * lin][k]
            w = [0.0, 0.3 * ang, ang, 7.0 * ang][(k + 1) % 4]
            cmd[j, 6:9] = v_dir[j] * v if k != 2 else [0.0, v, 0.0]
            cmd[j, 9:12] = w_dir[j] * w if (k + 1) % 4 != 2 else [0.0, 0.0, w]
    else:
        cmd[:, 6:9] = v_dir * lin * scale
        cmd[:, 9:12] = w_dir * ang * scale
    return cmd, q_out, arms


@pytest.mark.parametrize("seed", RNG_SEEDS)
@pytest.mark.parametrize("case", ["zero", "below", "at", "just_above", "far_above", "mixed"])
@pytest.mark.parametrize("bounds", ["both", "linear", "angular"])
def test_limit_speeds_equals_twin(seed: int, case: str, bounds: str) -> None:
    rng = np.random.default_rng(seed)
    n = (4 if case == "mixed" else 1) + seed % 5  # mixed: every arm kind at least once
    lin, ang = rng.uniform(0.2, 3.0), rng.uniform(0.5, 6.0)
    cmd, q_out, arms = _limit_case(rng, n, lin, ang, case)
    lin_b = None if bounds == "angular" else lin
    ang_b = None if bounds == "linear" else ang
    dt = float(rng.uniform(1e-4, 0.02))
    (k_cmd, k_q, k_lim), (t_cmd, t_q, t_lim) = _limit_both(cmd, q_out, arms, dt, lin_b, ang_b)
    assert k_lim == t_lim
    assert k_lim == {"zero": False, "below": False, "at": False}.get(case, True)
    np.testing.assert_allclose(k_cmd, t_cmd, rtol=0.0, atol=1e-15)
    np.testing.assert_allclose(k_q, t_q, rtol=0.0, atol=1e-15)
    # The bounds hold, nothing else changed.
    if lin_b is not None:
        assert np.linalg.norm(k_cmd[:, 6:9], axis=1).max() <= lin * (1.0 + 1e-12)
    if ang_b is not None:
        assert np.linalg.norm(k_cmd[:, 9:12], axis=1).max() <= ang * (1.0 + 1e-12)
    assert np.array_equal(k_cmd[:, 3:6], cmd[:, 3:6])
    if not k_lim:
        assert np.array_equal(k_cmd, cmd) and np.array_equal(k_q, q_out)


bound = st.one_of(st.none(), st.floats(1e-3, 10.0))
speed_factor = st.sampled_from([0.0, 0.5, 1.0, 1.0 + 1e-15, 2.0, 1e6])


@settings(max_examples=150, deadline=None)
@given(
    st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3), st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3),
    direction, direction, quaternion, bound, bound, speed_factor, speed_factor, st.floats(1e-4, 0.05),
)
def test_limit_speeds_equals_twin_for_any_rates(p_arm, p_cmd, v_dir, w_dir, q_arm, lin, ang, fv, fw, dt) -> None:  # type: ignore[no-untyped-def]
    v = np.asarray(v_dir) / np.linalg.norm(v_dir) * (1.0 if lin is None else lin) * fv
    w = np.asarray(w_dir) / np.linalg.norm(w_dir) * (1.0 if ang is None else ang) * fw
    cmd = np.zeros((1, 12))
    cmd[0, 0:3], cmd[0, 6:9], cmd[0, 9:12] = p_cmd, v, w
    arms = np.zeros((1, 16))
    arms[0, 0:3], arms[0, 12:16] = p_arm, q_arm
    q_out = np.array([[0.5, 0.5, 0.5, 0.5]])
    (k_cmd, k_q, k_lim), (t_cmd, t_q, t_lim) = _limit_both(cmd, q_out, arms, dt, lin, ang)
    assert k_lim == t_lim
    np.testing.assert_allclose(k_cmd, t_cmd, rtol=1e-15, atol=1e-15)
    np.testing.assert_allclose(k_q, t_q, rtol=0.0, atol=1e-15)
    assert np.all(np.isfinite(k_cmd)) and np.all(np.isfinite(k_q))


# --------------------------------------------------------------------------- the planner's tick
def _planner_tick_twin(  # type: ignore[no-untyped-def]
    dt, obj, arms, settled, gamma, fresh, bound, chain, frame_target, tau, frame_values, centroid, rate, epsilon,
    max_speed, target, q_target, symmetric, axes, twist_free, measured_rates, step_matrix, arm_matrices, r,
    q_in_object, x, q, deviation, virtual_states, virtual_orientations, commands, command_orientations, limited,
    max_linear, max_angular,
):
    """kernels.planner_tick from the numpy twins of its parts, on the same arrays in place."""
    fault = _input_fault_twin(obj, arms, bound)
    if fault != kernels.INPUT_OK:
        return fault, settled, gamma, 0.0, 0.0, True, False
    if not settled:
        chain[:], frame_values[:], settled = _frame_twin(chain, frame_target, tau, dt)
    target[:], q_target[:], (dist, gd, gdd) = _attractor_twin(obj, frame_values, centroid, gamma, rate, epsilon, max_speed)
    if symmetric:
        twist_free[:] = _remove_twist_twin(arms, virtual_orientations, virtual_states, axes)
        arms = twist_free
    measured_rates[:] = arms[:, 6:12]
    inputs = dict(dt=dt, step=step_matrix, G=arm_matrices, r=r, q_obj=q_in_object, arms=arms, target=target, q_target=q_target)
    state = dict(x=x, q=q, deviation=deviation, virtual_states=virtual_states, virtual_orientations=virtual_orientations)
    finite, ref = _vo_twin(inputs, state, fresh)
    x[:3], x[6:] = ref["x"][:3], ref["x"][6:]  # the chart slot is never written
    q[:], deviation[:], virtual_states[:] = ref["q"], ref["deviation"], ref["virtual_states"]
    virtual_orientations[:], commands[:], command_orientations[:] = (
        ref["virtual_orientations"], ref["commands"], ref["command_orientations"],
    )
    gamma = 1.0 - (1.0 - gamma) * np.exp(-rate * dt / (dist + epsilon))
    was_limited = False
    if limited:
        was_limited = _limit_twin(
            commands, command_orientations, arms, dt, max_linear if max_linear < math.inf else None,
            max_angular if max_angular < math.inf else None,
        )
        if was_limited:
            deviation[:] = (virtual_states - commands).sum(axis=0)
    return fault, settled, float(gamma), gd, gdd, finite, was_limited


def _tick_case(seed: int, n: int, symmetric: bool, limited: bool, settled: bool, fault: str):  # type: ignore[no-untyped-def]
    """Random arguments of kernels.planner_tick (as a list, the arrays fresh)."""
    i, s = _vo_case(seed, n)
    rng = np.random.default_rng(100 + seed)
    obj = rng.normal(size=19)
    obj[3:7] *= 1.4
    target = np.r_[rng.normal(size=3), _unit(rng)]
    chain = np.c_[target[:3] + rng.normal(size=(3, 3)) * 0.1, rng.normal(size=(3, 3)) * 0.1]
    values = rng.normal(size=19)
    values[9:13] = _unit(rng)
    axes = rng.normal(size=(n, 3))
    arms = i["arms"]
    if fault == "nan":
        arms[n - 1, 7] = np.nan
    elif fault == "object_q":
        obj[3:7] = 0.0
    # Bounds below the commands' speeds (the state's rates are ~1 m/s) when limited.
    max_linear, max_angular = (0.5, 0.8) if limited else (math.inf, math.inf)
    return [
        i["dt"], obj, arms, settled, rng.uniform(0.0, 1.0), seed % 2 == 0, 1e6, chain, target, 0.02, values,
        rng.normal(size=3) * 0.1, 1.3, 0.05, 0.7 if seed % 3 else math.inf, np.zeros(24), np.zeros(4),
        symmetric, axes / np.linalg.norm(axes, axis=1, keepdims=True), np.zeros((n, 16)), np.zeros((n, 6)),
        i["step"], i["G"], i["r"], i["q_obj"], s["x"], s["q"], s["deviation"], s["virtual_states"],
        s["virtual_orientations"], np.zeros((n, 12)), np.zeros((n, 4)), limited, max_linear, max_angular,
    ]


def _to_blocks(flat):  # type: ignore[no-untyped-def]
    """planner_tick's arguments (its state in the blocks of coreach.ds.rows) from the twin's
    argument list (one array per quantity): the blocks are new arrays."""
    (dt, obj, arms, settled, gamma, fresh, bound, chain, frame_target, tau, frame_values, centroid, rate, eps,
     max_speed, target, q_target, symmetric, axes, twist_free, measured_rates, step_matrix, arm_matrices, r,
     q_in_object, x, q, deviation, virtual_states, virtual_orientations, commands, command_orientations, limited,
     max_linear, max_angular) = flat
    n = arms.shape[0]
    frame = np.zeros(rows.FRAME_SIZE)
    frame[rows.FRAME_CHAIN:rows.FRAME_TARGET] = chain.ravel()
    frame[rows.FRAME_TARGET:rows.FRAME_VALUES] = frame_target
    frame[rows.FRAME_VALUES:rows.FRAME_SIZE] = frame_values
    planner = np.zeros(rows.ATTRACTOR_SIZE + rows.PLANNER_ARM_SIZE * n)
    attractor, p_axes, p_rows, p_rates = rows.planner_views(planner, n)
    p_axes[:], p_rows[:], p_rates[:] = axes, twist_free, measured_rates
    vo_block = np.zeros(rows.vo_block_size(n))
    vo, arm_states, arm_orientations, matrices = rows.vo_views(vo_block, n)
    m_step, m_arms, m_r = rows.vo_matrix_views(matrices, n)
    m_step[:], m_arms[:], m_r[:] = step_matrix, arm_matrices, r
    attractor[rows.ATTRACTOR_CENTROID:rows.ATTRACTOR_TARGET] = centroid
    attractor[rows.ATTRACTOR_TARGET:rows.ATTRACTOR_ORIENTATION] = target
    attractor[rows.ATTRACTOR_ORIENTATION:rows.ATTRACTOR_SIZE] = q_target
    vo[rows.VO_STATE:rows.VO_ORIENTATION], vo[rows.VO_ORIENTATION:rows.VO_DEVIATION] = x, q
    vo[rows.VO_DEVIATION:rows.VO_SIZE] = deviation
    arm_states[rows.VIRTUAL_STATE], arm_states[rows.COMMAND] = virtual_states, commands
    arm_orientations[rows.VIRTUAL_ORIENTATION] = virtual_orientations
    arm_orientations[rows.COMMAND_ORIENTATION] = command_orientations
    arm_orientations[rows.REACH_ORIENTATION] = q_in_object
    inp = np.concatenate([obj, arms.ravel()])  # as PlannerInput.block
    state = np.concatenate([frame, planner, vo_block])  # as the planner's (rows.planner_state_views)
    assert state.shape == (rows.planner_state_size(n),)
    return [
        dt, inp, settled, gamma, fresh, bound, tau, state, rate, eps, max_speed, symmetric, limited, max_linear,
        max_angular,
    ]


def _from_blocks(args):  # type: ignore[no-untyped-def]
    """The twin's argument list from planner_tick's: the blocks' quantities as views."""
    (dt, inp, settled, gamma, fresh, bound, tau, state, rate, eps, max_speed, symmetric, limited, max_linear,
     max_angular) = args
    n = (inp.shape[0] - 19) // 16
    obj, arms = inp[:19], inp[19:].reshape(n, 16)
    frame, planner, vo_block = rows.planner_state_views(state, n)
    vo, arm_states, arm_orientations, matrices = rows.vo_views(vo_block, n)
    attractor, axes, twist_free, measured_rates = rows.planner_views(planner, n)
    step_matrix, arm_matrices, r = rows.vo_matrix_views(matrices, n)
    return [
        dt, obj, arms, settled, gamma, fresh, bound, frame[rows.FRAME_CHAIN:rows.FRAME_TARGET].reshape(3, 6),
        frame[rows.FRAME_TARGET:rows.FRAME_VALUES], tau, frame[rows.FRAME_VALUES:rows.FRAME_SIZE],
        attractor[rows.ATTRACTOR_CENTROID:rows.ATTRACTOR_TARGET], rate, eps, max_speed,
        attractor[rows.ATTRACTOR_TARGET:rows.ATTRACTOR_ORIENTATION],
        attractor[rows.ATTRACTOR_ORIENTATION:rows.ATTRACTOR_SIZE], symmetric, axes, twist_free, measured_rates,
        step_matrix, arm_matrices, r, arm_orientations[rows.REACH_ORIENTATION], vo[rows.VO_STATE:rows.VO_ORIENTATION],
        vo[rows.VO_ORIENTATION:rows.VO_DEVIATION], vo[rows.VO_DEVIATION:rows.VO_SIZE],
        arm_states[rows.VIRTUAL_STATE], arm_orientations[rows.VIRTUAL_ORIENTATION], arm_states[rows.COMMAND],
        arm_orientations[rows.COMMAND_ORIENTATION], limited, max_linear, max_angular,
    ]


def _planner_tick_blocks_twin(*args):  # type: ignore[no-untyped-def]
    """The twin on planner_tick's arguments (the blocks written in place through their views)."""
    return _planner_tick_twin(*_from_blocks(args))


def test_tick_blocks_round_trip() -> None:
    """The blocks hold each quantity once, where the twin's list has it: packing then viewing
    gives the list back."""
    flat = _tick_case(4, 3, True, True, False, "plain")
    for a, b in zip(flat, _from_blocks(_to_blocks(flat)), strict=True):
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)
            assert a.shape == b.shape
        else:
            assert a == b


@pytest.mark.parametrize("seed", RNG_SEEDS)
@pytest.mark.parametrize("case", ["plain", "symmetric", "limited", "settled", "nan", "object_q"])
def test_planner_tick_equals_twin(seed: int, case: str) -> None:
    """The whole tick in one call equals its parts' numpy twins run in turn: every array it writes,
    gamma, its rates and the flags; an input fault writes nothing."""
    n = 1 + seed % 3
    args = _tick_case(seed, n, case == "symmetric", case == "limited", case == "settled", case)
    copy = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
    blocks = _to_blocks(args)
    got = kernels.planner_tick(*blocks)
    args = _from_blocks(blocks)
    want = _planner_tick_twin(*copy)
    assert got[0] == want[0] and got[1] == want[1] and got[5:] == want[5:]
    np.testing.assert_allclose(got[2:5], want[2:5], rtol=1e-12, atol=1e-14)
    if case in ("nan", "object_q"):
        assert got[0] != kernels.INPUT_OK
    else:
        assert got[0] == kernels.INPUT_OK
    if case == "limited":
        assert got[6]
    for k, (a, b) in enumerate(zip(args, copy)):
        if isinstance(a, np.ndarray):
            np.testing.assert_allclose(a, b, rtol=1e-11, atol=1e-12, err_msg=f"argument {k}")
    fresh = _tick_case(seed, n, case == "symmetric", case == "limited", case == "settled", case)
    if case in ("nan", "object_q"):  # nothing written
        for a, b in zip(args, fresh):
            if isinstance(a, np.ndarray):
                np.testing.assert_array_equal(a, b)


def test_planner_tick_is_its_two_halves() -> None:
    """tick_attractor then tick_step (the planner's path for a new time step or an LPV VO) give
    the one-call tick bit for bit."""
    args = _tick_case(3, 2, True, True, False, "plain")
    halves = [a.copy() if isinstance(a, np.ndarray) else a for a in args]
    blocks = _to_blocks(args)
    got = kernels.planner_tick(*blocks)
    args = _from_blocks(blocks)
    (dt, obj, arms, settled, gamma, fresh, bound, chain, frame_target, tau, frame_values, centroid, rate, eps,
     max_speed, target, q_target, *step) = halves
    fault, settled, dist, gd, gdd = kernels.tick_attractor(
        dt, obj, arms, settled, gamma, bound, chain, frame_target, tau, frame_values, centroid, rate, eps, max_speed,
        target, q_target,
    )
    finite, gamma, limited = kernels.tick_step(dt, arms, dist, gamma, fresh, rate, eps, target, q_target, *step)
    assert got == (fault, settled, gamma, gd, gdd, finite, limited)
    for a, b in zip(args, halves):
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b)


class _TwinKernels:
    """coreach.kernels with the one-call tick replaced by its numpy twin."""

    planner_tick = staticmethod(_planner_tick_blocks_twin)

    def __getattr__(self, name: str):  # type: ignore[no-untyped-def]
        return getattr(kernels, name)


@pytest.mark.parametrize("max_angular_speed", [None, 40.0])
def test_planner_with_the_kernel_tick_equals_its_numpy_twin_in_closed_loop(monkeypatch, max_angular_speed) -> None:  # type: ignore[no-untyped-def]
    """300 closed-loop ticks of a throw-like planner (the throw's gains and 1.5 m/s bound, a
    grasp-symmetry axis, a rod at 4 m/s spinning at 3 rad/s), limited at every tick: the same
    commands and statuses as the planner ticking through the numpy twin. (A much lower angular
    bound makes this loop chaotic: there the planner itself departs by O(1) from a 1e-16 nudge of
    the input.)"""
    import coreach.planner
    from coreach.harness import ConstantVelocityObject, KinematicArms
    from coreach.planner import Planner, PlannerConfig, PlannerStatus

    def run():  # type: ignore[no-untyped-def]
        p = np.array([[0.0, 0.3, 0.0], [0.0, -0.3, 0.0]])
        q = np.array([[1.0, 0.0, 0.0, 0.0], quat_from_axis_angle([1.0, 0.0, 0.0], np.pi)])
        planner = Planner(PlannerConfig(
            p_reach_in_object=p, q_reach_in_object=q, grasp_symmetry_axis=[0.0, 1.0, 0.0],
            vo_stiffness=900.0, arm_stiffness=3600.0, vo_rotation_stiffness=900.0, arm_rotation_stiffness=3600.0,
            frame_time_constant=0.005, max_linear_speed=1.5, max_angular_speed=max_angular_speed,
        ))
        obj = ConstantVelocityObject([2.0, 0.1, 0.8], [-4.0, 0.0, 0.3], angular_velocity=[0.0, 0.0, 3.0])
        arms = KinematicArms(position=np.array([[0.2, -0.5, 0.5], [0.2, 0.5, 0.5]]), orientation=np.tile([1.0, 0.0, 0.0, 0.0], (2, 1)))
        planner.reset(obj.state(0.0), arms.position, arms.orientation, intercept_position=[0.7, 0.0, 0.7])
        planner.prepare(0.002)
        rows, statuses = [], []
        for k in range(300):
            if k == 150:
                planner.set_intercept([0.7, 0.05, 0.72], [1.0, 0.0, 0.0, 0.0])
            out = planner.step(0.002, obj.state(k * 0.002), arms.position, arms.orientation, arms.velocity, arms.angular_velocity)
            rows.append(np.c_[out.position_next, out.velocity_next, out.angular_velocity_next, out.orientation_next])
            statuses.append(out.status)
            arms.track(out, 0.002)
        return np.array(rows), statuses, planner.gamma

    new, s_new, g_new = run()
    with monkeypatch.context() as m:
        m.setattr(coreach.planner, "kernels", _TwinKernels())
        old, s_old, g_old = run()
    assert s_new == s_old and s_new.count(PlannerStatus.LIMITED) > 100
    np.testing.assert_allclose(new, old, rtol=0.0, atol=1e-12)
    assert g_new == pytest.approx(g_old, rel=1e-12) and 0.0 < g_new < 1.0


@pytest.mark.parametrize("n", [1, 2, 5])
def test_command_deviation_equals_numpys_sum(n: int) -> None:
    rng = np.random.default_rng(n)
    virtual, commands = rng.normal(size=(2, n, 12))
    virtual[:, 0], commands[:, 0] = -0.0, 0.0  # all -0.0 terms: numpy's sum (from +0.0) gives +0.0
    out = np.full(12, np.nan)
    kernels.command_deviation(virtual, commands, out)
    want = (virtual - commands).sum(axis=0)
    assert np.array_equal(out, want) and np.array_equal(np.signbit(out), np.signbit(want))


def test_the_kernel_reads_the_blocks_in_the_layout_of_ds_rows() -> None:
    """kernels/ds.py's copy of the block layout (a kernel file imports nothing of the package) is
    coreach.ds.rows's, and each block's quantities tile it."""
    from coreach.kernels import ds as kernel_ds

    for name in ("FRAME_CHAIN", "FRAME_TARGET", "FRAME_VALUES", "FRAME_SIZE", "VO_STATE", "VO_ORIENTATION",
                 "VO_DEVIATION", "VO_SIZE", "ATTRACTOR_CENTROID", "ATTRACTOR_TARGET", "ATTRACTOR_ORIENTATION",
                 "ATTRACTOR_SIZE", "VIRTUAL_STATE", "COMMAND", "VIRTUAL_ORIENTATION", "COMMAND_ORIENTATION",
                 "REACH_ORIENTATION", "ARM_STATES", "ARM_ORIENTATIONS"):
        assert getattr(kernel_ds, name) == getattr(rows, name), name
    from coreach.planner_io import ARM_ROW_SIZE, OBJECT_ROW_SIZE, PlannerInput

    assert (kernel_ds.INPUT_OBJECT_ROW, kernel_ds.INPUT_ARM_ROW) == (OBJECT_ROW_SIZE, ARM_ROW_SIZE)
    assert kernel_ds.PLANNER_AXIS + kernel_ds.PLANNER_ROW + kernel_ds.PLANNER_RATES == rows.PLANNER_ARM_SIZE
    for n in (1, 2, 4):  # the planner's whole state: the frame's, the planner's and the VO's blocks in turn
        frame, planner, vo = rows.planner_state_views(np.zeros(rows.planner_state_size(n)), n)
        assert (frame.size, planner.size, vo.size) == (rows.FRAME_SIZE, rows.ATTRACTOR_SIZE + rows.PLANNER_ARM_SIZE * n, rows.vo_block_size(n))
    inp = PlannerInput(3)  # its rows are views of its block, in this order
    assert inp.object_row.base is inp.block and inp.arm_rows.base is inp.block
    assert np.shares_memory(inp.block[:OBJECT_ROW_SIZE], inp.object_row)
    assert np.shares_memory(inp.block[OBJECT_ROW_SIZE:OBJECT_ROW_SIZE + ARM_ROW_SIZE], inp.arm_rows[0])
    assert (rows.FRAME_TARGET - rows.FRAME_CHAIN, rows.FRAME_VALUES - rows.FRAME_TARGET) == (18, 7)
    assert rows.FRAME_SIZE - rows.FRAME_VALUES == 19
    assert (rows.VO_ORIENTATION - rows.VO_STATE, rows.VO_DEVIATION - rows.VO_ORIENTATION, rows.VO_SIZE - rows.VO_DEVIATION) == (12, 4, 12)
    assert (rows.ATTRACTOR_TARGET - rows.ATTRACTOR_CENTROID, rows.ATTRACTOR_ORIENTATION - rows.ATTRACTOR_TARGET) == (3, 24)
    assert rows.ATTRACTOR_SIZE - rows.ATTRACTOR_ORIENTATION == 4
    assert sorted((rows.VIRTUAL_STATE, rows.COMMAND)) == list(range(rows.ARM_STATES))
    assert sorted((rows.VIRTUAL_ORIENTATION, rows.COMMAND_ORIENTATION, rows.REACH_ORIENTATION)) == list(
        range(rows.ARM_ORIENTATIONS)
    )


def _retarget_twin(state: np.ndarray, p: np.ndarray, q: np.ndarray) -> None:
    """Twin of kernels.frame_retarget: the scalar code InterceptFrame.set_target ran before
    (so3's one-quaternion helpers), which the kernel must equal bit for bit."""
    from coreach.so3 import quat_exp_one, quat_log_one, quat_multiply_one

    chain, target = state[rows.FRAME_CHAIN:rows.FRAME_TARGET].reshape(3, 6), state[rows.FRAME_TARGET:rows.FRAME_VALUES]
    old = tuple(target[3:7].tolist())
    new = tuple(float(c) for c in q)
    if sum(a * b for a, b in zip(old, new, strict=True)) < 0.0:
        new = tuple(-c for c in new)
    new_conj = (new[0], -new[1], -new[2], -new[3])
    for stage in chain:
        turned = quat_multiply_one(quat_exp_one(*stage[3:6].tolist()), old)
        stage[3:6] = quat_log_one(quat_multiply_one(turned, new_conj))
    target[0:3] = p
    target[3:7] = new


@pytest.mark.parametrize("seed", range(64))
def test_frame_retarget_equals_twin_exactly(seed: int) -> None:
    rng = np.random.default_rng(seed)
    state = rng.normal(size=rows.FRAME_SIZE) * [1e-6, 0.05, 1.0, 3.0][seed % 4]
    state[rows.FRAME_TARGET + 3:rows.FRAME_VALUES] = _unit(rng)
    p, q = rng.normal(size=3), _unit(rng)
    ref = state.copy()
    _retarget_twin(ref, p, q)
    kernels.frame_retarget(state, p, q)
    assert np.array_equal(state, ref)


@pytest.mark.parametrize("seed", range(32))
def test_intercept_retarget_equals_the_planners_checked_steps(seed: int) -> None:
    """The one-call re-plan: as_quaternion's normalisation (numpy's norm), the centroid offset
    as Planner._frame_origin adds it, then frame_retarget; bit for bit."""
    from coreach._validate import as_quaternion

    rng = np.random.default_rng(seed)
    state = rng.normal(size=rows.FRAME_SIZE) * 0.1
    state[rows.FRAME_TARGET + 3:rows.FRAME_VALUES] = _unit(rng)
    block = np.zeros(rows.ATTRACTOR_SIZE)
    if seed % 2:
        block[rows.ATTRACTOR_CENTROID:rows.ATTRACTOR_TARGET] = rng.normal(size=3) * 0.2
    p, q = rng.normal(size=3), rng.normal(size=4) * [1e-3, 1.0, 7.0, 1.0][seed % 4]
    q_unit = as_quaternion("q", q)
    c = block[rows.ATTRACTOR_CENTROID:rows.ATTRACTOR_TARGET]
    origin = p + np.array(kernels.quat_rotate(*q_unit.tolist(), *c.tolist())) if seed % 2 else p.copy()
    ref = state.copy()
    _retarget_twin(ref, origin, q_unit)
    assert kernels.intercept_retarget(state, block, p, q, 1e3)
    assert np.array_equal(state, ref)


@pytest.mark.parametrize(
    "p, q",
    [
        ([np.nan, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]), ([np.inf, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),
        ([2e3, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]), ([1e3, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0]),  # at the bound: undecided
        ([1e200, 1e200, 0.0], [1.0, 0.0, 0.0, 0.0]), ([0.1, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]),
        ([0.1, 0.0, 0.0], [np.nan, 0.0, 0.0, 0.0]), ([0.1, 0.0, 0.0], [1e300, 1e300, 0.0, 0.0]),
        ([0.1, 0.0], [1.0, 0.0, 0.0, 0.0]), ([0.1, 0.0, 0.0], [1.0, 0.0, 0.0]),
    ],
)
def test_intercept_retarget_refuses_without_writing(p: list[float], q: list[float]) -> None:
    state = np.random.default_rng(0).normal(size=rows.FRAME_SIZE)
    before = state.copy()
    assert not kernels.intercept_retarget(state, np.zeros(rows.ATTRACTOR_SIZE), np.array(p), np.array(q), 1e3)
    assert np.array_equal(state, before)


def test_the_planner_and_vo_matrix_blocks_are_laid_out_as_ds_rows() -> None:
    """kernels/ds.py's copy of the planner and VO matrices blocks' layouts is coreach.ds.rows's:
    contiguous parts in order filling the block, the arm row that of the planner's input."""
    from coreach.kernels import ds as kernel_ds
    from coreach.planner_io import ARM_ROW_SIZE

    assert (kernel_ds.PLANNER_AXIS, kernel_ds.PLANNER_ROW, kernel_ds.PLANNER_RATES) == (3, ARM_ROW_SIZE, 6)
    assert rows.PLANNER_ARM_SIZE == kernel_ds.PLANNER_AXIS + kernel_ds.PLANNER_ROW + kernel_ds.PLANNER_RATES
    assert (kernel_ds.STEP_COLUMNS, kernel_ds.ARM_STEP_SIZE, kernel_ds.REACH_POINT) == (36, 144, 3)
    for n in (1, 2, 5):
        for block, parts, shapes in (
            (np.arange(rows.ATTRACTOR_SIZE + rows.PLANNER_ARM_SIZE * n, dtype=float), rows.planner_views,
             [(rows.ATTRACTOR_SIZE,), (n, 3), (n, ARM_ROW_SIZE), (n, 6)]),
            (np.arange(12 * (36 + 12 * n) + 147 * n, dtype=float), rows.vo_matrix_views,
             [(12, 36 + 12 * n), (n, 12, 12), (n, 3)]),
            (np.arange(rows.vo_block_size(n), dtype=float), rows.vo_views,
             [(rows.VO_SIZE,), (rows.ARM_STATES, n, 12), (rows.ARM_ORIENTATIONS, n, 4), (12 * (36 + 12 * n) + 147 * n,)]),
        ):
            views = parts(block, n)
            assert [v.shape for v in views] == shapes
            assert all(v.base is block and v.flags.c_contiguous for v in views)
            assert np.array_equal(np.concatenate([v.ravel() for v in views]), block)

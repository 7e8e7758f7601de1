"""Each compiled kernel against a pure-numpy reference twin written here, to round-off."""

import math

import numpy as np
import pytest
from scipy.special import logsumexp

from coreach import kernels
from coreach.ds.lpv import spring_damper_matrix
from coreach.ds.virtual_object import embed
from coreach.so3 import quat_exp, quat_log, quat_multiply, quat_normalize, quat_rotate, quat_to_matrix
from coreach.workspace.reachability import quadratic_features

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
    return dict(x=x, q=q, deviation=ge.sum(axis=0), virtual_states=xv,
                virtual_orientations=quat_multiply(q, i["q_obj"]), commands=cmd, command_orientations=q_cmd)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_vo_step_equals_twin(seed: int) -> None:
    n, fresh = 1 + seed % 4, seed % 3 == 0
    i, s = _vo_case(seed, n)
    ref = _vo_twin(i, {k: v.copy() for k, v in s.items()}, fresh)
    got = dict(s, commands=np.zeros((n, 12)), command_orientations=np.zeros((n, 4)))
    finite = kernels.vo_step(
        i["dt"], i["step"], i["G"], i["r"], i["q_obj"], i["arms"], i["target"], i["q_target"],
        got["x"], got["q"], got["deviation"], fresh, got["virtual_states"], got["virtual_orientations"],
        got["commands"], got["command_orientations"],
    )
    assert finite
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


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_mixture_log_likelihood_equals_logsumexp(seed: int) -> None:
    rng = np.random.default_rng(seed)
    k = 1 + 7 * seed
    W = rng.normal(size=(k, 10))
    W[:, 0:3] = -np.abs(W[:, 0:3]) * 50.0  # concave, as a Gaussian's log-density
    points = rng.normal(size=(37, 3))
    out = np.empty(37)
    kernels.mixture_log_likelihood(points, W, out)
    assert np.allclose(out, logsumexp(W @ quadratic_features(points), axis=0), rtol=1e-13, atol=1e-12)
    # Far points: every component underflows in exp, the shifted log-sum-exp does not.
    far = points * 1e3
    kernels.mixture_log_likelihood(far, W, out)
    assert np.isfinite(out).all()
    assert np.allclose(out, logsumexp(W @ quadratic_features(far), axis=0), rtol=1e-13)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_reaching_points_equal_rotated_offsets(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(9, 4)) * rng.uniform(0.5, 2.0)  # not unit: the homogeneous form
    p, offsets = rng.normal(size=(9, 3)), rng.normal(size=(4, 3))
    out = np.empty((9, 4, 3))
    kernels.reaching_points(q, p, offsets, out)
    norm2 = np.einsum("ki,ki->k", q, q)[:, None, None]
    ref = p[:, None, :] + norm2 * np.einsum("kab,ib->kia", quat_to_matrix(quat_normalize(q)), offsets)
    assert np.allclose(out, ref, rtol=1e-13, atol=1e-13)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_own_points_in_time_equals_travel_bound(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m, n = 50, 1 + seed % 3
    t = np.sort(rng.uniform(0.0, 1.0, m))
    x, p_ee, inv_speed = rng.normal(size=(m, n + 1, 3)) * 0.5, rng.normal(size=(n, 3)) * 0.5, rng.uniform(0.3, 1.0, n)
    out = np.empty(m, dtype=np.bool_)
    kernels.own_points_in_time(t, x, p_ee, inv_speed, 0.05, out)
    travel = np.linalg.norm(x[:, :n] - p_ee, axis=2) * inv_speed
    ref = ((t - 0.05)[:, None] - travel >= 0.0).all(axis=1)
    assert np.array_equal(out, ref)


# Twin of the intercept-search kernels: every frame, every assignment, brute force in numpy.
def _search_case(seed: int, m: int = 120, n: int = 2, r: int = 3, k: int = 4) -> dict:
    """Random object frames (m), n arms, r reaching points, every injective assignment, and
    per-arm mixtures of k components (arm 1 uses k - 1 of them: the padding is never read)."""
    import itertools

    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0.0, 1.0, m))
    p = rng.normal(size=(m, 3)) * 0.4
    q = rng.normal(size=(m, 4)) * rng.uniform(0.5, 2.0, (m, 1))  # not unit: normalised inside
    W = rng.normal(size=(n, k, 10))
    W[:, :, 0:3] = -np.abs(W[:, :, 0:3]) * 5.0
    counts = np.array([k] + [k - 1] * (n - 1), dtype=np.int64)
    W[1:, k - 1] = np.nan  # padding
    return dict(
        t=t, p=p, q=q, p_reach=rng.normal(size=(r, 3)) * 0.2, checked=rng.normal(size=(n, r, 3)) * 0.2,
        p_ee=rng.normal(size=(n, 3)) * 0.3, inv_speed=rng.uniform(0.5, 2.0, n), t_ready=0.2,
        assignments=np.array(list(itertools.permutations(range(r), n)), dtype=np.int64),
        W=W, counts=counts, thresholds=rng.normal(size=n), min_score=-2.0,
    )


def _search_twin(c: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(time_ok, worst, ok)``, each (A, m): timing, smallest score over the arms, feasibility."""
    R = quat_to_matrix(quat_normalize(c["q"]))  # (m, 3, 3)
    x = c["p"][:, None, :] + np.einsum("mab,ib->mia", R, c["p_reach"])  # (m, r, 3)
    w = c["p"][:, None, None, :] + np.einsum("mab,jib->mjia", R, c["checked"])  # (m, n, r, 3)
    n = c["p_ee"].shape[0]
    score = np.stack([
        logsumexp(c["W"][j, : c["counts"][j]] @ quadratic_features(w[:, j].reshape(-1, 3)), axis=0).reshape(w.shape[0], -1)
        - c["thresholds"][j] for j in range(n)
    ], axis=1)  # (m, n, r)
    slack = (c["t"] - c["t_ready"])[:, None, None] - np.linalg.norm(
        x[:, None, :, :] - c["p_ee"][None, :, None, :], axis=3
    ) * c["inv_speed"][None, :, None]  # (m, n, r)
    arms = np.arange(n)
    s_a = score[:, arms[None, :], c["assignments"]]  # (m, A, n)
    time_ok = (slack[:, arms[None, :], c["assignments"]] >= 0.0).all(axis=2).T
    worst = s_a.min(axis=2).T
    return time_ok, worst, time_ok & (worst >= c["min_score"])


def _arms(c: dict) -> tuple:
    return (c["p_reach"], c["checked"], c["p_ee"], c["inv_speed"], c["t_ready"], c["assignments"], c["W"],
            c["counts"], c["thresholds"], c["min_score"])


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_first_and_nearest_feasible_frame_equal_twin(seed: int) -> None:
    c = _search_case(seed)
    time_ok, worst, ok = _search_twin(c)
    A, m = ok.shape
    order = np.random.default_rng(seed).permutation(m)
    got_ok, got_worst = np.empty(A, dtype=np.bool_), np.empty(A)
    pos = kernels.first_feasible_frame(c["t"], c["p"], c["q"], order, *_arms(c), m, got_ok, got_worst)
    feasible = ok[:, order].any(axis=0)
    assert pos == (int(np.argmax(feasible)) if feasible.any() else -1)
    if pos >= 0:
        k = order[pos]
        assert np.array_equal(got_ok, ok[:, k])
        # The smallest score where feasible (what the choice of assignment reads), below the
        # margin elsewhere (the scoring of an infeasible assignment stops at its first failing arm).
        assert np.allclose(got_worst[ok[:, k]], worst[ok[:, k], k], rtol=1e-12, atol=1e-12)
        assert (got_worst[~ok[:, k]] < c["min_score"]).all()
    # Nearest feasible to a point, within a radius; ties to the earlier frame.
    centre, radius = c["p"][seed % m], 0.5
    d = np.linalg.norm(c["p"] - centre, axis=1)
    near_ok = ok.any(axis=0) & (d <= radius)
    k = kernels.nearest_feasible_frame(c["t"], c["p"], c["q"], centre, radius, m, *_arms(c), got_ok, got_worst)
    assert k == (int(np.argmin(np.where(near_ok, d, np.inf))) if near_ok.any() else -1)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_earliest_feasible_frame_is_the_first_feasible_one_of_an_interval(seed: int) -> None:
    """Pass by pass, with a few frames per pass: the exact earliest frame whenever feasibility is
    one window longer than the first pass's spacing (frames evenly spaced or not)."""
    rng = np.random.default_rng(seed)
    c = _search_case(seed, m=1000)
    c["min_score"] = -np.inf  # every workspace test passes: the timing decides
    c["t"] = np.cumsum(rng.uniform(0.5, 1.5, 1000)) * 1e-3 if seed % 2 else np.arange(1000) * 1e-3
    c["t_ready"] = float(c["t"][rng.integers(200, 990)])
    c["p_ee"] = c["p"][0, None].repeat(2, axis=0)  # far from nothing: slack = t - t_ready - small
    c["inv_speed"] = np.full(2, 1e-6)
    _, _, ok = _search_twin(c)
    feasible = ok.any(axis=0)
    assert feasible.any() and feasible[np.argmax(feasible):].all()  # one window, to the end
    got_ok, got_worst = np.empty(ok.shape[0], dtype=np.bool_), np.empty(ok.shape[0])
    for per_pass in (8, 64, 2000):
        k = kernels.earliest_feasible_frame(c["t"], c["p"], c["q"], per_pass, *_arms(c), got_ok, got_worst)
        assert k == int(np.argmax(feasible))
    # Random feasibility: one pass over every frame finds the first; short passes find a
    # feasible frame, never an earlier one.
    c = _search_case(seed, m=300)
    _, _, ok = _search_twin(c)
    feasible = ok.any(axis=0)
    k = kernels.earliest_feasible_frame(c["t"], c["p"], c["q"], 300, *_arms(c), got_ok, got_worst)
    assert k == (int(np.argmax(feasible)) if feasible.any() else -1)
    short = kernels.earliest_feasible_frame(c["t"], c["p"], c["q"], 8, *_arms(c), got_ok, got_worst)
    assert short == -1 or (feasible[short] and short >= k)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_best_scoring_frame_equals_twin(seed: int) -> None:
    c = _search_case(seed, m=60)
    _, worst, _ = _search_twin(c)
    k, a = kernels.best_scoring_frame(c["t"], c["p"], c["q"], 64, c["p_reach"], c["checked"], c["assignments"],
                                      c["W"], c["counts"], c["thresholds"])
    assert worst[a, k] == pytest.approx(worst.max(), rel=1e-12)
    # One Gaussian per arm along a straight path, one assignment: the smallest score over the
    # arms is concave along the path (one peak), which passes of 8 frames find too.
    t = np.arange(2000) * 1e-3
    W = np.zeros((2, 1, 10))
    for j, centre in enumerate(([0.1, 0.2, 0.0], [-0.3, 0.0, 0.1])):
        W[j, 0, 0:3] = -5.0
        W[j, 0, 6:9] = 10.0 * np.array(centre)
        W[j, 0, 9] = -5.0 * float(np.dot(centre, centre))
    c.update(t=t, p=np.c_[t - 1.0, np.zeros(2000), np.zeros(2000)], q=np.tile([1.0, 0.0, 0.0, 0.0], (2000, 1)),
             W=W, counts=np.ones(2, dtype=np.int64), assignments=np.array([[0, 1]]))
    _, worst, _ = _search_twin(c)
    k, a = kernels.best_scoring_frame(c["t"], c["p"], c["q"], 8, c["p_reach"], c["checked"], c["assignments"],
                                      c["W"], c["counts"], c["thresholds"])
    assert worst[a, k] == pytest.approx(worst.max(), rel=1e-12)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_intercept_pose_and_segment_projections_equal_twin(seed: int) -> None:
    c = _search_case(seed, m=5)
    rng = np.random.default_rng(seed)
    p, q = rng.normal(size=3), _unit(rng)
    assignment = c["assignments"][seed % c["assignments"].shape[0]]
    q_reach = _unit(rng, c["p_reach"].shape[0])
    n = assignment.size
    pose = np.empty(3), np.empty(4)
    out = np.empty((n, 3)), np.empty((n, 4)), np.empty(n), np.empty(n)
    low = kernels.intercept_pose(p, 2.5 * q, assignment, c["p_reach"], q_reach, c["checked"], c["p_ee"],
                                 c["inv_speed"], 0.3, True, c["W"], c["counts"], c["thresholds"], *pose, *out)
    assert low == (out[2].min(), out[3].min())
    assert np.array_equal(pose[0], p) and np.allclose(pose[1], q, atol=1e-15)
    R = quat_to_matrix(q)
    x = p + c["p_reach"][assignment] @ R.T
    w = p + np.stack([c["checked"][j, assignment[j]] for j in range(n)]) @ R.T
    scores = [logsumexp(c["W"][j, : c["counts"][j]] @ quadratic_features(w[j : j + 1]))
              - c["thresholds"][j] for j in range(n)]
    assert np.allclose(out[0], x, atol=1e-14)
    assert np.allclose(out[1], quat_multiply(q[None], q_reach[assignment]), atol=1e-15)
    assert np.allclose(out[2], scores, rtol=1e-12, atol=1e-12)
    assert np.allclose(out[3], 0.3 - np.linalg.norm(x - c["p_ee"], axis=1) * c["inv_speed"], atol=1e-14)
    # Projections onto the segments either side of sample 2, nearest first.
    t, path, qs = np.arange(5.0), rng.normal(size=(5, 3)), _unit(rng, 5)
    target = path[2] + rng.normal(size=3) * 0.3
    got = np.empty(2), np.empty((2, 3)), np.empty((2, 4))
    count = kernels.segment_projections(target, 2, t, path, qs, *got)
    ref = []
    for k0, k1 in ((1, 2), (2, 3)):
        seg = path[k1] - path[k0]
        s = float(np.clip((target - path[k0]) @ seg / (seg @ seg), 0.0, 1.0))
        if (k0 == 2 and s <= 0.0) or (k1 == 2 and s >= 1.0):
            continue
        q1 = qs[k1] if qs[k0] @ qs[k1] >= 0.0 else -qs[k1]
        qi = (1.0 - s) * qs[k0] + s * q1
        pt = path[k0] + s * seg
        ref.append((float(np.sum((pt - target) ** 2)), k0 + s, pt, qi / np.linalg.norm(qi)))
    ref.sort(key=lambda item: item[0])
    assert count == len(ref)
    for i, (_, t_ref, p_ref, q_ref) in enumerate(ref):
        assert got[0][i] == pytest.approx(t_ref, abs=1e-14)
        assert np.allclose(got[1][i], p_ref, atol=1e-14) and np.allclose(got[2][i], q_ref, atol=1e-15)


@pytest.mark.parametrize("fault", ["none", "nan_time", "inf_q", "far", "nan_p", "order", "zero_q"])
def test_path_fault_equals_twin(fault: str) -> None:
    rng = np.random.default_rng(5)
    t, p, q = np.arange(6.0), rng.normal(size=(6, 3)), _unit(rng, 6)
    expected = {"none": 0, "nan_time": 1, "inf_q": 1, "far": 2, "nan_p": 2, "order": 3, "zero_q": 4}[fault]
    if fault == "nan_time":
        t[3] = np.nan
    elif fault == "inf_q":
        q[2, 1] = -np.inf
    elif fault == "far":
        p[4, 2] = 2e6
    elif fault == "nan_p":
        p[0, 0] = np.nan
    elif fault == "order":
        t[2] = t[1]
    elif fault == "zero_q":
        q[5] = 1e-10
    twin = (
        kernels.PATH_NONFINITE if not (np.isfinite(t).all() and np.isfinite(q).all())
        else kernels.PATH_POSITION if not np.abs(p).max() <= 1e6
        else kernels.PATH_ORDER if not (np.diff(t) > 0.0).all()
        else kernels.PATH_ZERO_QUATERNION if np.einsum("mi,mi->m", q, q).min() < 1e-18
        else kernels.PATH_OK
    )
    assert twin == expected
    assert kernels.path_fault(t, p, q, 1e6) == twin


def test_time_uniform_frames_cover_the_span() -> None:
    t = np.r_[np.arange(100) * 1e-3, 0.2013 + np.arange(30) * 0.1]  # dense, then sparse
    out = np.empty(16, dtype=np.int64)
    size = kernels.time_uniform_frames(t, 0, t.size, 16, out)
    frames = out[:size]
    assert frames[0] == 0 and frames[-1] == t.size - 1 and (np.diff(frames) > 0).all()
    # Each target time's first frame at or after it.
    targets = np.linspace(t[0], t[-1], 16)
    assert np.array_equal(frames, np.unique(np.searchsorted(t, targets)))
    # Bunched times (all but the last at once): evenly in index instead.
    bunched = np.r_[np.arange(99) * 1e-12, 1.0]
    size = kernels.time_uniform_frames(bunched, 0, 100, 16, out)
    assert size == 16 and out[0] == 0 and out[15] == 99 and (np.diff(out[:16]) > 0).all()


# --------------------------------------------------------------------------- IK (robots.ik)
@pytest.mark.parametrize("fault", ["none", "nan_p", "inf_q", "far", "zero_q", "huge_q"])
def test_unit_targets_equal_twin(fault: str) -> None:
    rng = np.random.default_rng(2)
    p, quat = rng.normal(size=(3, 3)), rng.normal(size=(3, 4)) * 3.0
    if fault == "nan_p":
        p[1, 2] = np.nan
    elif fault == "inf_q":
        quat[2, 0] = np.inf
    elif fault == "far":
        p[0, 0] = -2e150
    elif fault == "zero_q":
        quat[1] = 0.0
    elif fault == "huge_q":
        quat[0] = 1e200
    # The twin: the numpy code the kernel replaced in coreach.robots.ik.tasks.
    norm2 = np.einsum("ij,ij->i", quat, quat)
    ok = bool(norm2.min() > 1e-18) and math.isfinite(norm2.sum()) and bool(np.abs(p).max() < 1e150)
    ref = quat / np.sqrt(norm2)[:, None] if ok else quat.copy()
    out = quat.copy()
    assert kernels.unit_targets(p, out, 1e150) is ok
    assert np.allclose(out, ref, rtol=0.0, atol=2e-16) if ok else np.array_equal(out, ref, equal_nan=True)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_inside_by_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    lower, upper = -rng.uniform(1.0, 2.0, (2, 7)), rng.uniform(1.0, 2.0, (2, 7))
    lower[0, 3], upper[1, 6] = -np.inf, np.inf
    gap = np.full((2, 7), 0.01)
    q = rng.uniform(lower.clip(-2.0) + 0.02, upper.clip(None, 2.0) - 0.02)
    if seed % 2:
        q[1, seed % 7] = upper[1, seed % 7] - 0.005 if np.isfinite(upper[1, seed % 7]) else lower[1, seed % 7] + 0.005
    ref = bool((np.minimum(q - lower, upper - q) > gap).all())
    assert kernels.inside_by(q, lower, upper, gap) is ref


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_broadphase_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n_geoms, n_pairs = 12, 40
    xpos = rng.uniform(-1.0, 1.0, (n_geoms, 3))
    point, centre = rng.integers(0, n_geoms, n_pairs), rng.integers(0, n_geoms, n_pairs)
    rot = np.tile(np.eye(3), (n_pairs, 1, 1))
    half = np.zeros((n_pairs, 3))
    boxes = rng.uniform(size=n_pairs) < 0.3
    rot[boxes] = np.linalg.qr(rng.normal(size=(int(boxes.sum()), 3, 3)))[0]
    half[boxes] = rng.uniform(0.1, 0.5, (int(boxes.sum()), 3))
    reach2 = rng.uniform(0.2, 1.0, n_pairs) ** 2
    reach2[::7] = np.inf
    # The twin: ClearanceLimit.candidates before the kernel.
    local = np.einsum("kij,ki->kj", rot, xpos[point] - xpos[centre])
    outside = np.maximum(np.abs(local) - half, 0.0)
    ref = np.flatnonzero(np.einsum("ij,ij->i", outside, outside) <= reach2)
    out = np.empty(n_pairs, dtype=np.int64)
    m = kernels.broadphase(xpos, point, centre, rot, half, reach2, out)
    assert 0 < m < n_pairs
    assert np.array_equal(out[:m], ref)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_clearance_rows_equal_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m, nv = 6, 14
    fromto = rng.normal(size=(m, 6))
    fromto[1, 3:] = fromto[1, :3]  # coincident witness points
    jac = rng.normal(size=(m + 2, 2, 3, nv))  # buffers have spare slots
    dist = rng.uniform(-0.01, 0.15, m)
    dist[2] = -0.005
    gain, d_min, floor = 0.5, 0.04, -0.002
    # The twin: ClearanceLimit.compute_qp_inequalities before the kernel.
    normal = fromto[:, 3:] - fromto[:, :3]
    norm = np.sqrt(np.einsum("ij,ij->i", normal, normal))
    flat = norm < 1e-15
    normal[flat], norm[flat] = (1.0, 0.0, 0.0), 1.0
    apart = dist >= 0.0
    normal *= (np.where(apart, -1.0, 1.0) / norm)[:, None]
    G_ref = np.einsum("ki,kij->kj", normal, jac[:m, 1] - jac[:m, 0])
    h_ref = np.maximum(gain * (dist - d_min), floor)
    h_ref[~apart] = floor
    G, h = np.empty((m, nv)), np.empty(m)
    kernels.clearance_rows(fromto, jac, dist, gain, d_min, floor, G, h)
    assert np.allclose(G, G_ref, rtol=1e-14, atol=1e-14)
    assert np.array_equal(h, h_ref)


# --------------------------------------------------------------------------- arm-state filter
def _aligned(q: np.ndarray, reference: np.ndarray) -> np.ndarray:
    """Twin of the sign choice: each row of q with the sign nearest the row of reference."""
    return q * np.where(np.sum(q * reference, axis=-1, keepdims=True) < 0.0, -1.0, 1.0)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_blend_orientations_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q_from, q_to = _unit(rng, 3), _unit(rng, 3)
    a = rng.uniform(0.0, 1.0)
    out = np.empty((3, 4))
    kernels.blend_orientations(q_from, q_to, a, out)
    ref = quat_normalize(q_from + a * (_aligned(q_to, q_from) - q_from))
    assert np.allclose(out, ref, rtol=0.0, atol=1e-15)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_commanded_rotation_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q_prev = _unit(rng, 3)
    # Small rotations as a 2 ms command makes them, one of them on the far sign.
    q_cmd = quat_multiply(quat_exp(rng.normal(size=(3, 3)) * [1e-9, 1e-3, 0.3][seed % 3]), q_prev)
    q_cmd[1] *= -1.0
    q_out, w_out = np.empty((3, 4)), np.empty((3, 3))
    kernels.commanded_rotation(q_cmd, q_prev, 0.002, q_out, w_out)
    q_ref = _aligned(q_cmd, q_prev)
    w_ref = quat_log(quat_multiply(q_ref, q_prev * [1.0, -1.0, -1.0, -1.0])) / 0.002
    assert np.array_equal(q_out, q_ref)
    assert np.allclose(w_out, w_ref, rtol=1e-12, atol=1e-12)


# --------------------------------------------------------------------------- command guard
@pytest.mark.parametrize("case", ["inside", "range", "speed", "step", "nan", "no_step_check"])
def test_command_within_equals_twin(case: str) -> None:
    rng = np.random.default_rng(3)
    lower, upper = -rng.uniform(1.0, 2.0, (2, 7)), rng.uniform(1.0, 2.0, (2, 7))
    mid, half = 0.5 * (lower + upper), 0.5 * (upper - lower)
    speed, step = rng.uniform(1.0, 2.0, (2, 7)), np.full((2, 7), 0.004)
    reference = rng.uniform(lower + 0.1, upper - 0.1)
    q, qd = reference + rng.uniform(-0.003, 0.003, (2, 7)), rng.uniform(-0.9, 0.9, (2, 7))
    if case == "range":
        q[1, 2] = upper[1, 2] + 1e-9
    elif case == "speed":
        qd[0, 6] = -1.01 * speed[0, 6]
    elif case in ("step", "no_step_check"):
        q[0, 0] = reference[0, 0] + 0.005
    elif case == "nan":
        qd[1, 1] = np.nan
    check = case != "no_step_check"
    # The twin: CommandGuard.check's fast-path test before the kernel.
    ref = bool(
        (np.abs(q - mid) <= half).all()
        and (np.abs(qd) <= speed).all()
        and (not check or (np.abs(q - reference) <= step).all())
    )
    assert ref is (case in ("inside", "no_step_check"))
    assert kernels.command_within(q, qd, mid, half, speed, reference, step, check) is ref


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_gram_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    W, e = rng.normal(size=(26, 14)), rng.normal(size=26)
    H, c = np.empty((14, 14)), np.empty(14)
    kernels.gram(W, e, 1e-6, H, c)
    # The twin: TickQP.set_objective before the kernel (mink.build_ik's form).
    H_ref = W.T @ W + 1e-6 * np.eye(14)
    c_ref = -(e @ W)
    assert np.allclose(H, H_ref, rtol=1e-13, atol=1e-14) and np.array_equal(H, H.T)
    assert np.allclose(c, c_ref, rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_acceleration_box_equals_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    qd, reach = rng.normal(size=14), rng.uniform(1e-5, 1e-4, 14)
    qd[3], reach[5] = 0.0, np.inf  # at rest; an unlimited joint
    lower, upper = np.empty(14), np.empty(14)
    kernels.acceleration_box(qd, 0.002, reach, lower, upper)
    # The twin: AccelerationLimit's box before the kernel.
    assert np.array_equal(lower, np.minimum(qd, 0.0) * 0.002 - reach)
    assert np.array_equal(upper, np.maximum(qd, 0.0) * 0.002 + reach)

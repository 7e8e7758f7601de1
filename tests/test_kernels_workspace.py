"""The workspace kernels (coreach.kernels.workspace: the mixture scorer and the intercept search)
against pure-numpy reference twins written here, to round-off."""

import numpy as np
import pytest
from scipy.special import logsumexp

from coreach import kernels
from coreach.so3 import quat_multiply, quat_normalize, quat_to_matrix
from coreach.workspace import search_layout as layout
from coreach.workspace.reachability import quadratic_features

RNG_SEEDS = range(8)


def _unit(rng: np.random.Generator, n: int | None = None) -> np.ndarray:
    return quat_normalize(rng.normal(size=(4,) if n is None else (n, 4)))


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


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_mixture_below_a_floor_is_a_bound_below_it(seed: int) -> None:
    """With a floor, mixture_at returns the density where it may reach the floor, else a value
    between the density and the floor (what a search that only needs "below" reads)."""
    rng = np.random.default_rng(seed)
    W = rng.normal(size=(6, 10))
    W[:, 0:3] = -np.abs(W[:, 0:3]) * 5.0
    comp = np.empty(6)
    for _ in range(200):
        x, y, z = rng.normal(size=3)
        exact = kernels.mixture_at(x, y, z, W, 6, comp, -np.inf)
        assert exact == pytest.approx(float(logsumexp(W @ quadratic_features(np.array([[x, y, z]])))), rel=1e-13, abs=1e-12)
        floor = exact + rng.normal() * 3.0
        got = kernels.mixture_at(x, y, z, W, 6, comp, floor)
        assert got == exact or exact <= got < floor


def _intercept_at_frame_twin(c, k, refine, p_near, now, reaction, min_score, assignment, q_reach):  # type: ignore[no-untyped-def]
    """InterceptPlanner.replan's rule-2 refinement as written before the fused kernel: each
    segment projection (nearest first) scored by intercept_pose until one passes, else frame k."""
    n = assignment.size
    t_c, p_c, q_c = np.empty(2), np.empty((2, 3)), np.empty((2, 4))
    count = kernels.segment_projections(p_near, k, c["t"], c["p"], c["q"], t_c, p_c, q_c) if refine else 0
    poses = [(float(t_c[i]), p_c[i], q_c[i]) for i in range(count)] + [(float(c["t"][k]), c["p"][k], c["q"][k])]
    for i, (t_star, p_star, q_star) in enumerate(poses):
        out = np.empty(3), np.empty(4), np.empty((n, 3)), np.empty((n, 4)), np.empty(n), np.empty(n)
        score, _ = kernels.intercept_pose(p_star, q_star, assignment, c["p_reach"], q_reach, c["checked"], c["p_ee"],
                                          c["inv_speed"], (t_star - now) - reaction, True, c["W"], c["counts"],
                                          c["thresholds"], *out)
        if i == len(poses) - 1 or (score >= min_score and float(out[5].min()) >= 0.0):
            return t_star, score, out
    raise AssertionError


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_intercept_at_frame_equals_the_refinement_it_fused(seed: int) -> None:
    c = _search_case(seed, m=40)
    rng = np.random.default_rng(seed)
    q_reach = _unit(rng, c["p_reach"].shape[0])
    n = c["p_ee"].shape[0]
    scratch = np.empty(2), np.empty((2, 3)), np.empty((2, 4))
    for trial in range(20):
        k = int(rng.integers(0, 40))
        refine = trial % 4 != 0
        p_near = c["p"][k] + rng.normal(size=3) * 0.1
        now, min_score = float(rng.uniform(-0.5, 0.5)), float(rng.normal() * 2.0)
        assignment = c["assignments"][trial % c["assignments"].shape[0]]
        out = np.empty(3), np.empty(4), np.empty((n, 3)), np.empty((n, 4)), np.empty(n), np.empty(n)
        t_star, score = kernels.intercept_at_frame(
            k, c["t"], c["p"], c["q"], refine, p_near, now, 0.05, min_score, assignment, c["p_reach"], q_reach,
            c["checked"], c["p_ee"], c["inv_speed"], c["W"], c["counts"], c["thresholds"], *out, *scratch,
        )
        t_ref, score_ref, out_ref = _intercept_at_frame_twin(c, k, refine, p_near, now, 0.05, min_score, assignment, q_reach)
        assert t_star == t_ref and score == score_ref
        for got, ref in zip(out, out_ref):
            np.testing.assert_array_equal(got, ref)


@pytest.mark.parametrize("fault", ["none", "now", "p_ee_nan", "p_ee_far", "path"])
def test_replan_fault_checks_the_inputs_then_the_path_and_finds_the_window(fault: str) -> None:
    rng = np.random.default_rng(9)
    t, p, q = np.sort(rng.uniform(0.0, 2.0, 50)), rng.normal(size=(50, 3)), _unit(rng, 50)
    p_ee = rng.normal(size=(2, 3))
    now = 0.7
    if fault == "now":
        now = np.nan
    elif fault == "p_ee_nan":
        p_ee[1, 2] = np.nan
    elif fault == "p_ee_far":
        p_ee[0, 0] = -2e6
    elif fault == "path":
        t[5] = t[4]
    window = np.zeros(2, dtype=np.int64)
    code = kernels.replan_fault(now, 1.0, p_ee, t, p, q, 1e6, window)
    if fault in ("now", "p_ee_nan", "p_ee_far"):
        assert code == kernels.REPLAN_INPUT_FAULT
    elif fault == "path":
        assert code == kernels.path_fault(t, p, q, 1e6) == kernels.PATH_ORDER
    else:
        assert code == kernels.PATH_OK
        assert tuple(window) == (int(t.searchsorted(now, side="left")), int(t.searchsorted(now + 1.0, side="right")))


def _search_intercept_twin(c, q_reach, has_prev, p_prev, a_prev, hysteresis, per_pass, refine, now, reaction, margin):  # type: ignore[no-untyped-def]
    """InterceptPlanner.replan's rules as written before the fused kernel: rule 2, else rule 1,
    the assignment by numpy (argmax of where(ok, worst, -inf), the previous one kept within the
    margin), then intercept_at_frame."""
    A, n = c["assignments"].shape
    ok, worst = np.empty(A, dtype=np.bool_), np.empty(A)
    arms = (c["p_reach"], c["checked"], c["p_ee"], c["inv_speed"], now + reaction, c["assignments"], c["W"],
            c["counts"], c["thresholds"], c["min_score"])
    k, rule = -1, kernels.SEARCH_NONE
    if has_prev and hysteresis > 0.0:
        k = kernels.nearest_feasible_frame(c["t"], c["p"], c["q"], p_prev, hysteresis, per_pass, *arms, ok, worst)
        rule = kernels.SEARCH_NEAREST_PREVIOUS
    if k < 0:
        k = kernels.earliest_feasible_frame(c["t"], c["p"], c["q"], per_pass, *arms, ok, worst)
        rule = kernels.SEARCH_EARLIEST
        if k < 0:
            return kernels.SEARCH_NONE, None
    here = np.where(ok, worst, -np.inf)
    a = int(np.argmax(here))
    if has_prev and ok[a_prev] and here[a_prev] >= here[a] - margin:
        a = a_prev
    out = np.empty(3), np.empty(4), np.empty((n, 3)), np.empty((n, 4)), np.empty(n), np.empty(n)
    t_star, score = kernels.intercept_at_frame(
        k, c["t"], c["p"], c["q"], refine and rule == kernels.SEARCH_NEAREST_PREVIOUS, p_prev, now, reaction,
        c["min_score"], c["assignments"][a], c["p_reach"], q_reach, c["checked"], c["p_ee"], c["inv_speed"], c["W"],
        c["counts"], c["thresholds"], *out, np.empty(2), np.empty((2, 3)), np.empty((2, 4)),
    )
    return rule, (k, a, t_star, score, out)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_search_intercept_equals_the_rules_it_fused(seed: int) -> None:
    c = _search_case(seed, m=80)
    rng = np.random.default_rng(seed)
    q_reach = _unit(rng, c["p_reach"].shape[0])
    A, n = c["assignments"].shape
    rules = set()
    for trial in range(24):
        has_prev = trial % 3 != 0
        p_prev = c["p"][int(rng.integers(0, 80))] + rng.normal(size=3) * 0.05
        a_prev = int(rng.integers(0, A))
        hysteresis, now = float(rng.choice([0.0, 0.1, 0.5])), float(rng.choice([-1.0, -0.5, 0.0, 0.3, 2.0]))
        margin, refine = float(rng.choice([0.0, 0.5, np.inf])), bool(trial % 2)
        ok, worst = np.empty(A, dtype=np.bool_), np.empty(A)
        out = np.empty(3), np.empty(4), np.empty((n, 3)), np.empty((n, 4)), np.empty(n), np.empty(n)
        got = kernels.search_intercept(
            c["t"], c["p"], c["q"], has_prev, p_prev, a_prev, hysteresis, 16, refine, now, 0.05, margin, c["p_reach"],
            q_reach, c["checked"], c["p_ee"], c["inv_speed"], c["assignments"], c["W"], c["counts"], c["thresholds"],
            c["min_score"], ok, worst, *out, np.empty(2), np.empty((2, 3)), np.empty((2, 4)),
        )
        rule, ref = _search_intercept_twin(c, q_reach, has_prev, p_prev, a_prev, hysteresis, 16, refine, now, 0.05, margin)
        rules.add(rule)
        assert got[0] == rule
        if ref is None:
            continue
        assert got[1:] == ref[:4]
        for a, b in zip(out, ref[4]):
            np.testing.assert_array_equal(a, b)
    assert rules == {kernels.SEARCH_NONE, kernels.SEARCH_EARLIEST, kernels.SEARCH_NEAREST_PREVIOUS}


def _replan_twin(c, q_reach, now, horizon, best_effort, has_prev, t_prev, p_prev, a_prev, hysteresis, margin):  # type: ignore[no-untyped-def]
    """InterceptPlanner.replan as written before the fused call: replan_fault and the window,
    search_intercept on it, else the fallback of the old ``_infeasible`` (the previous intercept
    with the orientation of the first sample at or after it; the best-scoring frame; the sample
    nearest now) and its targets by intercept_pose."""
    A, n = c["assignments"].shape
    window = np.zeros(2, dtype=np.int64)
    code = kernels.replan_fault(now, horizon, c["p_ee"], c["t"], c["p"], c["q"], 1e6, window)
    if code != kernels.PATH_OK:
        return code, None
    lo, hi = window
    t, p, q = c["t"][lo:hi], c["p"][lo:hi], c["q"][lo:hi]
    out = np.empty(3), np.empty(4), np.empty((n, 3)), np.empty((n, 4)), np.empty(n), np.empty(n)
    if hi > lo:
        sub = dict(c, t=t, p=p, q=q)
        rule, ref = _search_intercept_twin(sub, q_reach, has_prev, p_prev, a_prev, hysteresis, 16, True, now, 0.05, margin)
        if ref is not None:
            return code, (rule, *ref[:4], ref[4])
    if has_prev:
        i = min(int(np.searchsorted(c["t"], t_prev)), c["t"].shape[0] - 1)
        rule, a, t_star, pose = kernels.REPLAN_PREVIOUS, a_prev, t_prev, (p_prev, c["q"][i])
    elif best_effort and hi > lo:
        k, a = kernels.best_scoring_frame(t, p, q, 8, c["p_reach"], c["checked"], c["assignments"], c["W"],
                                          c["counts"], c["thresholds"])
        rule, t_star, pose = kernels.REPLAN_BEST_SCORE, t[k], (p[k], q[k])
    else:
        i = int(np.argmin(np.abs(c["t"] - now)))
        rule, a, t_star, pose = kernels.REPLAN_NEAREST_NOW, 0, c["t"][i], (c["p"][i], c["q"][i])
    score, _ = kernels.intercept_pose(
        *pose, c["assignments"][a], c["p_reach"], q_reach, c["checked"], c["p_ee"], c["inv_speed"],
        (t_star - now) - 0.05, True, c["W"], c["counts"], c["thresholds"], *out,
    )
    return code, (rule, -1, a, t_star, score, out)


@pytest.mark.parametrize("seed", RNG_SEEDS)
def test_replan_intercept_equals_the_steps_it_fused(seed: int) -> None:
    c = _search_case(seed, m=80)
    for key in ("t", "p", "q"):
        c[key].setflags(write=False)  # a path's arrays
    rng = np.random.default_rng(seed)
    q_reach = _unit(rng, c["p_reach"].shape[0])
    A, n = c["assignments"].shape
    rules = set()
    for trial in range(30):
        has_prev = trial % 3 != 0
        t_prev = float(rng.uniform(0.0, 1.0))
        p_prev = c["p"][int(rng.integers(0, 80))] + rng.normal(size=3) * 0.05
        a_prev = int(rng.integers(0, A))
        hysteresis, margin = float(rng.choice([0.0, 0.1, 0.5])), float(rng.choice([0.0, np.inf]))
        now = float(rng.choice([-0.5, 0.0, 0.3, 0.9, 2.0, np.nan]))
        horizon, best_effort = float(rng.choice([0.05, 1.0])), bool(trial % 2)
        settings = np.zeros(kernels.N_SEARCH_SETTINGS)
        settings[kernels.SEARCH_HORIZON], settings[kernels.SEARCH_BOUND] = horizon, 1e6
        settings[kernels.SEARCH_HYSTERESIS], settings[kernels.SEARCH_PER_PASS] = hysteresis, 16
        settings[kernels.SEARCH_REFINE], settings[kernels.SEARCH_REACTION_TIME] = 1.0, 0.05
        settings[kernels.SEARCH_ASSIGNMENT_MARGIN], settings[kernels.SEARCH_MIN_SCORE] = margin, c["min_score"]
        settings[kernels.SEARCH_BEST_EFFORT_PER_PASS], settings[kernels.SEARCH_USE_WINDOW] = 8, 1.0
        arms = layout.arm_table(c["inv_speed"], c["thresholds"])
        out = np.empty(3), np.empty(4), np.empty((n, 3)), np.empty((n, 4)), np.empty(n)
        got = kernels.replan_intercept(
            now, best_effort, settings, c["t"], c["p"], c["q"], c["t"], c["p"], c["q"], has_prev, t_prev, p_prev,
            a_prev, c["p_ee"], c["p_reach"], q_reach, c["checked"], arms, c["assignments"], c["W"], c["counts"], *out,
        )
        code, ref = _replan_twin(c, q_reach, now, horizon, best_effort, has_prev, t_prev, p_prev, a_prev, hysteresis, margin)
        assert got[0] == code
        if ref is None:
            rules.add("fault")
            continue
        rules.add(got[1])
        assert got[1:6] == ref[:5]
        window = np.zeros(2, dtype=np.int64)
        kernels.replan_fault(now, horizon, c["p_ee"], c["t"], c["p"], c["q"], 1e6, window)
        assert got[6:] == tuple(window)  # the searched frames' window in the path
        # The arms' scores are the kernel's scratch now: every output but them.
        for a, b in zip(out, ref[5][:4] + ref[5][5:]):
            np.testing.assert_array_equal(a, b)
    assert {kernels.REPLAN_PREVIOUS, kernels.REPLAN_NEAREST_NOW, "fault"} <= rules

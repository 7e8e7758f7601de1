"""Stability certificate of Theorem 1 (paper Eq. 7), by linear matrix inequalities.

Theorem 1 holds if there are ``P_V > 0`` and ``P_R_j > 0`` with

    P_V A_k + A_k^T P_V < -Q_V      for every mixture component k (one common P_V),
    P_R_j A_R_j + A_R_j^T P_R_j < -Q_R_j   for every arm j.

The problems decouple: one semidefinite program for the virtual object (shared by all A_k) and
one per distinct arm matrix. Each is posed as: maximise the margin ``t`` subject to
``I <= P <= kappa I`` and ``P A + A^T P <= -t I``; the system is certified when ``t > 0``
(then ``Q = t I``). Normalising ``P >= I`` makes ``t`` comparable across matrices, and the upper
bound ``kappa`` keeps the problem bounded. The solution is re-checked with eigenvalues in numpy,
so a solver's tolerance never certifies a matrix that fails.

That re-check is cheap (eigenvalues of a few 6x6 matrices) where the solve is not (cvxpy, tens of
milliseconds to seconds): :func:`recheck` verifies a stored certificate on given matrices, and
:func:`certify_cached` solves each distinct set of gains once per process and re-checks the
stored answer afterwards, so an experiment that builds many planners spends its set-up in cvxpy
once.
"""

from __future__ import annotations

import logging
import warnings
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from coreach._validate import as_array, check_positive
from coreach.exceptions import CertificateError, ShapeError, UnstableSystemError

__all__ = [
    "LyapunovResult",
    "StabilityCertificate",
    "solve_common_lyapunov",
    "certify",
    "recheck",
    "certify_cached",
]

_log = logging.getLogger(__name__)

Array = NDArray[np.float64]

_SOLVERS = ("CLARABEL", "SCS")
#: Certificates by gains (matrices and kappa); at most this many are kept.
_CACHE_SIZE = 64
_CACHE: dict[bytes, StabilityCertificate] = {}


@dataclass(frozen=True)
class LyapunovResult:
    """Common quadratic Lyapunov function of a set of matrices.

    Attributes:
        P: The Lyapunov matrix (n, n), with ``I <= P <= kappa I``.
        margin: ``t``: largest eigenvalue of every ``P A + A^T P`` is at most ``-margin``
            (verified in numpy, not only by the solver).
        certified: ``margin > 0``.
        solver: Name of the solver that produced ``P``.
    """

    P: Array
    margin: float
    certified: bool
    solver: str


@dataclass(frozen=True)
class StabilityCertificate:
    """Result of :func:`certify` (paper Eq. 7).

    Attributes:
        P_V: Common Lyapunov matrix of the virtual-object components A_k.
        P_R: Lyapunov matrices of the arms, shape (n_arms, n, n).
        margin_V: Verified margin of the virtual object (``Q_V = margin_V I``).
        margins_R: Verified margins of the arms, shape (n_arms,).
    """

    P_V: Array
    P_R: Array
    margin_V: float
    margins_R: Array

    @property
    def certified(self) -> bool:
        """Every LMI of Eq. 7 holds with a positive margin."""
        return self.margin_V > 0.0 and bool(np.all(self.margins_R > 0.0))


def _verified_margin(P: Array, matrices: Array) -> float:
    worst = -np.inf
    for A in matrices:
        L = P @ A + A.T @ P
        worst = max(worst, float(np.linalg.eigvalsh(0.5 * (L + L.T)).max()))
    return -worst


def solve_common_lyapunov(matrices: ArrayLike, *, kappa: float = 1e4) -> LyapunovResult:
    """Find one ``P`` that makes every matrix in ``matrices`` (K, n, n) strictly dissipative.

    Args:
        matrices: The ``A_k``, shape (K, n, n) or (n, n).
        kappa: Upper bound on the condition number of ``P``.

    Raises:
        CertificateError: No solver produced a usable answer.
    """
    import cvxpy as cp  # imported here: cvxpy loads slowly and only construction needs it

    mats = np.asarray(matrices, dtype=np.float64)
    if mats.ndim == 2:
        mats = mats[None]
    n = mats.shape[1]
    kappa = check_positive("kappa", kappa)
    # Scaling the matrices does not change feasibility; it keeps the margin well scaled for the
    # solver when gains are large (stiffness of thousands).
    scale = max(1.0, float(np.abs(mats).max()))
    P = cp.Variable((n, n), symmetric=True)
    t = cp.Variable()
    eye = np.eye(n)
    cons = [P >> eye, P << kappa * eye]
    for A in mats / scale:
        cons.append(P @ A + A.T @ P << -t * eye)
    problem = cp.Problem(cp.Maximize(t), cons + [t <= 1e3])
    last_error: Exception | None = None
    for solver in _SOLVERS:
        try:
            # Accuracy warnings are moot: the answer is re-verified with eigenvalues below.
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                problem.solve(solver=solver)
        except Exception as exc:  # solver failures come in many types; try the next one
            last_error = exc
            _log.debug("LMI solver %s failed: %s", solver, exc)
            continue
        if P.value is None:
            continue
        P_val = 0.5 * (P.value + P.value.T)
        margin = _verified_margin(P_val, mats)
        return LyapunovResult(P=P_val, margin=margin, certified=margin > 0.0, solver=solver)
    raise CertificateError(
        f"no LMI solver ({', '.join(_SOLVERS)}) returned a solution"
        + (f": {last_error}" if last_error else f" (status {problem.status})")
    )


def _check_hurwitz(name: str, A: Array) -> None:
    eig = np.linalg.eigvals(A)
    worst = float(eig.real.max())
    if worst >= 0.0:
        raise UnstableSystemError(
            name, f"eigenvalue with real part {worst:.4g} >= 0 (a stable matrix has all < 0)"
        )


def certify(A_k: ArrayLike, A_R: ArrayLike, *, kappa: float = 1e4) -> StabilityCertificate:
    """Solve the LMIs of Theorem 1 (Eq. 7) for the VO components and the arm matrices.

    Args:
        A_k: Virtual-object components, shape (K, n, n) (or (n, n) for K = 1).
        A_R: Arm matrices, shape (n_arms, n, n) (or (n, n) for one arm).
        kappa: Condition-number bound on the Lyapunov matrices.

    Returns:
        The certificate, with ``P_V``, ``P_R`` and the verified margins.

    Raises:
        UnstableSystemError: Naming the first failing matrix (``"A_k[i]"``, ``"A_R[j]"``, or
            ``"A_k"`` when each component is stable but they share no Lyapunov function).
        ShapeError: Wrong shapes.
    """
    Ak, AR = _as_stacks(A_k, A_R)

    for i, A in enumerate(Ak):
        _check_hurwitz(f"A_k[{i}]", A)
    for j, A in enumerate(AR):
        _check_hurwitz(f"A_R[{j}]", A)

    vo = solve_common_lyapunov(Ak, kappa=kappa)
    if not vo.certified:
        raise UnstableSystemError(
            "A_k",
            f"every component is Hurwitz but no common P_V exists within condition number "
            f"{kappa:g} (best margin {vo.margin:.3g})",
        )
    P_R = np.empty_like(AR)
    margins = np.empty(AR.shape[0])
    solved: dict[bytes, LyapunovResult] = {}
    for j, A in enumerate(AR):
        key = A.tobytes()
        if key not in solved:
            solved[key] = solve_common_lyapunov(A, kappa=kappa)
        res = solved[key]
        if not res.certified:
            raise UnstableSystemError(
                f"A_R[{j}]", f"no P_R within condition number {kappa:g} (margin {res.margin:.3g})"
            )
        P_R[j] = res.P
        margins[j] = res.margin
    _log.info("Eq. 7 certified: margin_V=%.3g, min margin_R=%.3g", vo.margin, margins.min())
    return StabilityCertificate(P_V=vo.P, P_R=P_R, margin_V=vo.margin, margins_R=margins)


def _as_stacks(A_k: ArrayLike, A_R: ArrayLike) -> tuple[Array, Array]:
    Ak = np.asarray(A_k, dtype=np.float64)
    if Ak.ndim == 2:
        Ak = Ak[None]
    Ak = as_array("A_k", Ak, (None, None, None))
    n = Ak.shape[1]
    if Ak.shape[2] != n:
        raise ShapeError("A_k", Ak, "square matrices, shape (K, n, n)")
    AR = np.asarray(A_R, dtype=np.float64)
    if AR.ndim == 2:
        AR = AR[None]
    return Ak, as_array("A_R", AR, (None, n, n))


def _check_lyapunov_matrix(name: str, P: Array, kappa: float) -> None:
    if not np.allclose(P, P.T, rtol=0.0, atol=1e-9 * max(1.0, float(np.abs(P).max()))):
        raise CertificateError(f"{name} is not symmetric")
    eig = np.linalg.eigvalsh(0.5 * (P + P.T))
    # The solve bounds I <= P <= kappa I up to the solver's tolerance.
    if not (eig.min() > 0.0 and eig.max() <= kappa * (1.0 + 1e-6) * max(1.0, eig.min())):
        raise CertificateError(
            f"{name} has eigenvalues in [{eig.min():.3g}, {eig.max():.3g}]: not positive definite "
            f"with condition number <= {kappa:g}"
        )


def recheck(
    certificate: StabilityCertificate, A_k: ArrayLike, A_R: ArrayLike, *, kappa: float = 1e4
) -> StabilityCertificate:
    """Verify a stored certificate on the matrices of Eq. 7, with eigenvalues only (no solve).

    Args:
        certificate: ``P_V`` and ``P_R`` from an earlier :func:`certify` (margins are recomputed).
        A_k: Virtual-object components, shape (K, n, n) (or (n, n) for K = 1).
        A_R: Arm matrices, shape (n_arms, n, n) (or (n, n) for one arm).
        kappa: Condition-number bound the Lyapunov matrices must meet.

    Returns:
        The certificate with the margins verified on these matrices.

    Raises:
        CertificateError: ``certificate`` is not a :class:`StabilityCertificate`, its shapes do
            not match the matrices, or a ``P`` is not symmetric positive definite within ``kappa``.
        UnstableSystemError: A matrix the certificate does not make dissipative, named
            (``"A_k"`` or ``"A_R[j]"``).
    """
    if not isinstance(certificate, StabilityCertificate):
        raise CertificateError(
            f"certificate: expected a StabilityCertificate, got {type(certificate).__name__}"
        )
    Ak, AR = _as_stacks(A_k, A_R)
    n = Ak.shape[1]
    P_V = np.asarray(certificate.P_V, dtype=np.float64)
    P_R = np.asarray(certificate.P_R, dtype=np.float64)
    if P_V.shape != (n, n) or P_R.shape != AR.shape:
        raise CertificateError(
            f"certificate shapes P_V {P_V.shape}, P_R {P_R.shape}: expected ({n}, {n}) and {AR.shape}"
        )
    _check_lyapunov_matrix("P_V", P_V, kappa)
    margin_V = _verified_margin(P_V, Ak)
    if not margin_V > 0.0:
        raise UnstableSystemError("A_k", f"the stored P_V does not certify it (margin {margin_V:.3g})")
    margins = np.empty(AR.shape[0])
    for j, A in enumerate(AR):
        _check_lyapunov_matrix(f"P_R[{j}]", P_R[j], kappa)
        margins[j] = _verified_margin(P_R[j], A[None])
        if not margins[j] > 0.0:
            raise UnstableSystemError(
                f"A_R[{j}]", f"the stored P_R[{j}] does not certify it (margin {margins[j]:.3g})"
            )
    return StabilityCertificate(P_V=P_V, P_R=P_R, margin_V=margin_V, margins_R=margins)


def certify_cached(A_k: ArrayLike, A_R: ArrayLike, *, kappa: float = 1e4) -> StabilityCertificate:
    """:func:`certify`, solved once per distinct set of gains in this process.

    A repeated call finds the stored certificate and only re-checks it (:func:`recheck`); the
    answer is the one a fresh solve gives (the solve is deterministic). Raises as :func:`certify`.
    """
    Ak, AR = _as_stacks(A_k, A_R)
    kappa = check_positive("kappa", kappa)
    key = b"|".join((repr((Ak.shape, AR.shape, kappa)).encode(), Ak.tobytes(), AR.tobytes()))
    stored = _CACHE.get(key)
    if stored is not None:
        return recheck(stored, Ak, AR, kappa=kappa)
    result = certify(Ak, AR, kappa=kappa)
    if len(_CACHE) >= _CACHE_SIZE:
        _CACHE.pop(next(iter(_CACHE)))
    _CACHE[key] = result
    return result

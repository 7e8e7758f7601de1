"""The Eq. (7) certificate of Theorem 1."""

import numpy as np
import pytest

from coreach import UnstableSystemError
from coreach.ds.lpv import spring_damper_matrix as sd
from coreach.exceptions import CertificateError
from coreach.ds.stability import certify, solve_common_lyapunov


def test_stable_set_is_certified_and_verified() -> None:
    A_k = np.stack([sd(100, 20), sd(25, 10), sd(400, 30)])
    A_R = np.stack([sd(400, 40), sd(900, 60)])
    cert = certify(A_k, A_R)
    assert cert.certified and cert.margin_V > 0 and np.all(cert.margins_R > 0)
    # The returned matrices really satisfy Eq. 7, checked independently of the solver.
    for A in A_k:
        L = cert.P_V @ A + A.T @ cert.P_V
        assert np.linalg.eigvalsh(L).max() <= -cert.margin_V + 1e-6
    for P, A in zip(cert.P_R, A_R, strict=False):
        assert np.linalg.eigvalsh(P).min() >= 1.0 - 1e-6
        assert np.linalg.eigvalsh(P @ A + A.T @ P).max() < 0


def test_unstable_component_is_named() -> None:
    bad = sd(100, 20)
    bad[3, 3] = +5.0  # negative damping on x
    with pytest.raises(UnstableSystemError, match=r"A_k\[1\]") as err:
        certify(np.stack([sd(100, 20), bad]), sd(400, 40))
    assert err.value.matrix == "A_k[1]"


def test_unstable_arm_is_named() -> None:
    bad = sd(400, 40)
    bad[4, 1] = +400.0  # a spring that pushes away on y
    with pytest.raises(UnstableSystemError, match=r"A_R\[1\]"):
        certify(sd(100, 20), np.stack([sd(400, 40), bad]))


def test_hurwitz_components_without_common_lyapunov_are_refused() -> None:
    # Each is Hurwitz, but the switched pair is the classic example with no common P.
    A1 = np.array([[-1.0, 10.0], [0.0, -1.0]])
    A2 = np.array([[-1.0, 0.0], [10.0, -1.0]])
    assert solve_common_lyapunov(A1).certified and solve_common_lyapunov(A2).certified
    with pytest.raises(UnstableSystemError, match="no common P_V"):
        certify(np.stack([A1, A2]), A1)


def test_recheck_accepts_its_own_certificate_and_names_other_gains() -> None:
    from coreach.ds.stability import recheck

    A = sd(100.0, 20.0)
    A_R = np.stack([sd(400.0, 40.0)] * 2)
    cert = certify(A, A_R)
    again = recheck(cert, A, A_R)
    assert np.isclose(again.margin_V, cert.margin_V) and np.allclose(again.margins_R, cert.margins_R)
    # A P that certifies a stiff, well damped arm need not certify a soft, lightly damped one.
    soft = A_R.copy()
    soft[1] = sd(1e4, 0.5)
    with pytest.raises(UnstableSystemError, match=r"A_R\[1\]"):
        recheck(cert, A, soft)
    with pytest.raises(CertificateError, match="shapes"):
        recheck(cert, A, A_R[:1])
    with pytest.raises(CertificateError, match="StabilityCertificate"):
        recheck("P", A, A_R)  # type: ignore[arg-type]


def test_certify_cached_solves_each_set_of_gains_once(monkeypatch: pytest.MonkeyPatch) -> None:
    from coreach.ds import stability

    A = sd(123.0, 21.0)
    A_R = sd(456.0, 41.0)
    first = stability.certify_cached(A, A_R)

    def no_solve(*args: object, **kwargs: object) -> None:
        raise AssertionError("solved again")

    monkeypatch.setattr(stability, "solve_common_lyapunov", no_solve)
    second = stability.certify_cached(A, A_R)
    assert np.array_equal(second.P_V, first.P_V) and np.isclose(second.margin_V, first.margin_V)
    with pytest.raises(AssertionError, match="solved again"):
        stability.certify_cached(A, sd(457.0, 41.0))
